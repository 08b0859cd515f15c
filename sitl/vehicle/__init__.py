"""The simulated vehicle's autopilot: a small PX4-like flight stack around the plant."""
