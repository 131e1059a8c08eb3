"""One training run: its state, checkpoints, run-directory files and metrics sinks."""
