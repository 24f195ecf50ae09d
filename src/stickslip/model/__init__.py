"""The model: the cell and its frames, the config, errors, the engine protocol."""
