"""Tasks: ``pixelpilot run NAME`` and the commands of the CLI, wiring worlds, learner, hooks and reports."""
