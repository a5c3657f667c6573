"""Floor 4, the ground side: the MAVLink bridge for QGC and MAVProxy, pilot input, ArduSub
parameters, telemetry logs and the teleop session."""
