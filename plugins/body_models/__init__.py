"""Built-in body_models plugins (importing this package registers them)."""
