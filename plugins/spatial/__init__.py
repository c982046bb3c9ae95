"""Built-in spatial plugins (importing this package registers them)."""
