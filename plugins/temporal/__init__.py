"""Built-in temporal plugins (importing this package registers them)."""
