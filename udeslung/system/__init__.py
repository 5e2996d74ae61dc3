"""The rigid bodies: frames and rotations, the state, the physical parameters and their
presets, the attachment kinematics and the drones' inputs."""
