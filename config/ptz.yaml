# ptz_controller_node parameters.
ptz_controller_node:
  ros__parameters:
    rate_hz: 30.0
    timeout_s: 0.5
    hfov_deg: 60.0
    image_width: 1280
    image_height: 720
    pan_joint: pan_joint
    tilt_joint: tilt_joint
    zoom_joint: zoom_joint
    pan_sign: 1.0
    tilt_sign: 1.0
    kp: 4.0
    ki: 0.1
    kd: 0.05
    integral_limit: 0.5       # rad*s
    deadband_rad: 0.005
    max_rate: 1.5             # rad/s
    max_accel: 4.0            # rad/s^2
    zoom_target_fraction: 0.25
    zoom_band: 0.08
    zoom_gain: 1.0
    zoom_max_rate: 0.5        # 1/s
    zoom_centre_gate: 0.1     # zoom in only while the target is within this fraction of the centre
    zoom_edge_margin: 0.1     # zoom out when the box comes this close (fraction) to the frame edge
    compensate_latency: true  # subtract the rotation commanded since the detection's image was taken
    feedforward: 0.9          # share of the estimated target angular rate fed forward (0 = pure PID)
