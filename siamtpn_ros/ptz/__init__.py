"""The pan/tilt/zoom side: the control law, the simulated scene and head, their nodes, the closed loop."""
