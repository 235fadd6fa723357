"""sim_camera: renders the simulated field as the camera driver would publish it."""
