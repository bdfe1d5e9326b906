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
    # The operator's input (~/manual, ~/centre; see docs/console_manual_control.md).
    manual_timeout_s: 0.3       # a held manual rate older than this is not forwarded (at most 0.5)
    centre_gain: 3.0            # 1/s: click-to-centre turn rate per radian still to turn
    centre_tolerance_deg: 0.3   # click-to-centre ends this close to its goal...
    centre_time_limit_s: 3.0    # ...or after this long
