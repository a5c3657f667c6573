"""Floor 1, Model-4 as equations: parameters, fin charts, kinematics and the envelope, the 6-DOF
and 1-DOF models, the ocean current and the state estimator (Chapters 3-4)."""
