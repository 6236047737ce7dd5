"""Run folders: the saved config, checkpoints (safetensors + JSON), and finding the run in a folder."""
