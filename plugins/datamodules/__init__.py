"""Built-in datamodules plugins (importing this package registers them)."""
