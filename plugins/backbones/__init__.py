"""Built-in backbones plugins (importing this package registers them)."""
