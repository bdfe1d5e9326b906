# Head bridges (`bridge:=mavlink|onvif` in the launch files); see docs/real_heads.md.
# Both: cmd (the controller's JointState velocities) in, joint_states (the head's reported pose) out.
mavlink_gimbal_bridge:
  ros__parameters:
    connection: udpout:127.0.0.1:14555   # pymavlink: udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT, DEVICE,BAUD
    system_id: 1                # the bridge's MAVLink ids: an onboard computer of vehicle 1
    component_id: 191           # MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: 0            # gimbal manager's system; 0: the first that answers
    camera_component: 100       # MAV_CMD_SET_CAMERA_ZOOM goes here (MAV_COMP_ID_CAMERA)
    link_timeout_s: 3.0         # no HEARTBEAT from the manager's system this long: lost, head stopped
    max_rate_rad_s: 1.5         # pitch/yaw rates sent are limited to this
    zoom_full_rate: 0.5         # zoom rate (1/s) sent as full continuous zoom (the controller's zoom_max_rate)
    pan_sign: 1.0               # cmd * sign = REP 103: -1.0 for a head mounted upside down, or to undo
    tilt_sign: 1.0              #   the controller's own pan_sign/tilt_sign
    max_rate_hz: 10.0           # at most this many SET_PITCHYAW per second
    deadband_rad_s: 0.01        # a pan/tilt change below this is not sent
    zoom_deadband: 0.02         # a zoom-rate change below this is not sent
    timeout_s: 0.5              # no cmd this long: zero rates, once
    resend_s: 1.0               # an unchanged moving command is repeated this often
    retry_s: 2.0                # discovery and control requests repeat this often until answered
onvif_ptz_bridge:
  ros__parameters:
    host: ''                    # the camera's address: required
    port: 80
    user: ''
    password: ''                # prefer the environment variable: parameters can be read by `ros2 param get`
    password_env: ONVIF_PASSWORD
    profile: ''                 # media profile token; empty: the first with a PTZ configuration
    request_timeout_s: 2.0      # unanswered this long: the camera is lost, reconnect every retry_s
    camera_timeout_s: 1.0       # ContinuousMove's Timeout: the camera stops by itself after it
    status_hz: 5.0              # GetStatus polls per second into joint_states (0: none)
    pan_full_rate: 1.0          # rad/s the camera pans at full continuous speed (its data sheet)
    tilt_full_rate: 1.0         # rad/s
    zoom_full_rate: 0.5         # 1/s sent as full continuous zoom speed
    pan_range_deg: [-180.0, 180.0]   # pan angles at the ends of the camera's position space
    tilt_range_deg: [-90.0, 90.0]
    zoom_range: [1.0, 1.0]           # zoom factors at the ends of the zoom position space
    pan_sign: 1.0
    tilt_sign: 1.0
    max_rate_hz: 10.0
    deadband_rad_s: 0.01
    zoom_deadband: 0.02
    timeout_s: 0.5              # no cmd this long: Stop, once
    resend_s: 0.5               # below camera_timeout_s, so a steady command keeps the head moving
    retry_s: 2.0
