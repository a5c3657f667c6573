"""Floor 2, closed loops: thrust allocation, guidance, the autopilot, what each mode needs and
ArduSub's pilot modes."""
