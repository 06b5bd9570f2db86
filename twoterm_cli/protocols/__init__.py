"""Built-in study protocols (TOML): ``twoterm study NAME``."""
