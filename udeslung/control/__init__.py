"""References and control: load trajectories, the differential-flatness map and the
geometric controller."""
