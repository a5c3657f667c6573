"""Floor 0, the ground: errors, result files, and the state and fin-command layouts."""
