"""Floor 3, runs of the model: scenarios and their runner, assisted maneuvers, braking tests,
sweeps, calibration, and runs spread over dask."""
