# tracker_node parameters (ros2 run siamtpn_ros tracker_node --ros-args --params-file tracker.yaml).
tracker_node:
  ros__parameters:
    weights: ""               # checkpoint: official .pth.tar, bare state_dict or siamtpn_ros; "": the model below
    model: "default"          # the shipped model without weights: default (the accurate one) or fast
    backend: auto             # auto: the fastest that runs on this kind of CPU (siamtpn_core/backends/auto.py);
                              # or torch (fp32 reference, official equivalence), onnxruntime, openvino, amx, avx2
    precision: auto           # auto (the backend's fastest here), fp32, bf16 (openvino, amx),
                              # int8 (openvino, onnxruntime)
    threads: 1
    search_size: 0            # 0: the size the checkpoint was trained for (320 for official models)
    template_size: 0          # 0: the checkpoint's own (80)
    search_factor: 0.0        # crop side / sqrt(box area); 0: the checkpoint's own (5.0 for official models)
    template_factor: 0.0      # 0: the checkpoint's own (1.5)
    hanning_factor: 0.01      # official mode's cosine window weight (robust mode: robust_window_influence)
    score_threshold: 0.3      # below: no detection published for that frame
    lost_after_frames: 5      # weak frames in a row before the state turns LOST
    crop: official            # or warp: one affine warp (faster; within a grey level of the official crop)
    tracker_mode: robust      # robust: trusted state, re-detection, look-alikes, ego-motion;
                              # official: exactly the paper's tracker (what the equivalence checks use)
    robust_motion: true       # robust: search around a constant-velocity prediction, gate peaks by it
    robust_distractors: true  # robust: choose peaks by appearance too, remember look-alikes
    robust_redetect: true     # robust: while LOST, sweep the frame tile by tile with the stored template
    robust_window_influence: 0.3  # robust: weight of the cosine window on the score map
    robust_size_penalty: 0.15 # robust: penalty on a change of box size or aspect ratio (0: none)
    robust_own_slack: -1.0    # robust: a box must look as like the target as it stays, less this (0.1); <0: off
    robust_target_model: false  # robust: learn what tells the target from the peaks beside it online
    robust_tint_slack: 0.3    # robust: a box's mean chroma must be as close to the target's as it stays, less this; <0: off
    ego_motion: true          # robust: shift the search by the head's motion (joint_states + camera_info)
    pan_joint: pan_joint      # joint names in joint_states (REP 103: pan positive left, tilt positive down)
    tilt_joint: tilt_joint
    max_frame_age_ms: 500.0   # drop frames older than this; 0 disables (stamps of another clock are never judged)
    max_image_pixels: 16777216  # larger frames are refused (compressed ones before decoding); 0: no limit
    resolution_change_frames: 5  # frames in a row of another shape before the track stops (strays are ignored)
    compressed: false         # subscribe to image/compressed (jpeg, png) instead of image
    image_reliability: best_effort
    publish_debug_image: false
    class_id: target
