"""Floor 4, the real-time operator: key controls, the paced session and its log, failsafes."""
