# Default parameters of the AprilTag tracker (python -m apriltag_tracker.tracker).
# Arrays of reals must be written with decimal points (0.0, not 0).
apriltag_tracker:
  ros__parameters:
    # Input: "" subscribes to /camera/image_raw + /camera/camera_info; otherwise a device
    # index ("0"), device path (/dev/video0), video file or image folder.
    source: ""
    calibration_file: ""          # camera_info YAML; required with an own source
    width: 0                      # px, 0 = the source's own
    height: 0
    fps: 0.0                      # Hz; device rate or file replay rate, 0 = the file's own
    loop: false
    undistort: true
    image_reliable: false         # true: reliable /camera/image_raw (needs a reliable publisher)
    # Tag and detector
    family: tag36h11
    tag_ids: [0]
    tag_size: 0.04                # m, edge of the black square
    quad_decimate: 2.0
    nthreads: 1
    quad_sigma: 0.8               # px blur before the quad search (noise)
    decode_sharpening: 0.25
    min_decision_margin: 20.0
    refine_corners: true
    ambiguity_px: 1.0
    # Pose filter
    max_speed: 1.0                # m/s
    max_angular_speed: 6.0        # rad/s
    position_margin: 0.01         # m
    angle_margin: 0.25            # rad
    reacquire_after: 5
    forget_after: 1.0             # s
    # Palm angle: rotation of the object's angle_reference about palm_axis (output frame)
    palm_axis: [0.0, 0.0, 1.0]
    angle_reference: [1.0, 0.0, 0.0]
    # Frames and outputs
    camera_frame_id: camera_optical_frame
    palm_frame_id: palm
    publish_annotated: true
    frame_timeout: 2.0            # s without frames = camera fault
    retry_interval: 1.0           # s between reopen attempts
    diagnostics_period: 1.0       # s
    # Optional: camera_in_palm: [x, y, z, qx, qy, qz, qw]  (overrides the calibration file)
    # Optional: tag_in_object: 7 numbers per id of tag_ids
