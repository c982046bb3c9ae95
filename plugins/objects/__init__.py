"""Built-in objects plugins (importing this package registers them)."""
