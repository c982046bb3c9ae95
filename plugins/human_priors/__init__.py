"""Built-in human_priors plugins (importing this package registers them)."""
