"""Running experiments: configs and presets, run directories, the training driver."""
