"""The shipped training configs (YAML), installed as the package data
``cassie_mjx.configs``: see cassie_mjx.config.config_file."""
