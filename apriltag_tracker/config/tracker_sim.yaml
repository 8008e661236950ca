# The AprilTag tracker in the sim profile: images of the MuJoCo sim's `tag_cam` on
# /camera/image_raw + /camera/camera_info (intrinsics from camera_info), the apple's tag36h11
# id 0, poses out in the sim's palm frame with the apple's body frame, as /sim/object_pose.
#   python -m apriltag_tracker.tracker --ros-args --params-file apriltag_tracker/config/tracker_sim.yaml
# tests/apriltag_tracker/test_sim_frames.py checks these numbers against the sim's model.
apriltag_tracker:
  ros__parameters:
    use_sim_time: true
    source: ""                    # subscribe to the sim's camera topics
    # The sim publishes images best effort; true needs a reliable publisher (docs/calibration.md)
    image_reliable: false
    tag_ids: [0]
    tag_size: 0.0288              # m: mopac_ros.sim.hand_model.model.TAG_SIZE
    quad_decimate: 1.0            # 320x240 frames: the tag is ~30 px, too small to decimate
    # T_palm_camera of tag_cam's optical frame; the palm frame has its origin at the palm's
    # crane hole and the world's axes (docs/simulation.md). x y z (m), qx qy qz qw.
    camera_in_palm: [0.1, 0.0, -0.391, -0.119441471, -0.119441471, 0.696946006, 0.696946006]
    # T_apple_tag: the tag card's outer face 6.1 cm below the apple's centre (on a post); this
    # tracker's tag frame (z out of the face, i.e. down) is the MJCF `tag` site turned 180
    # degrees about y.
    tag_in_object: [0.0, 0.0, -0.061, 0.0, 1.0, 0.0, 0.0]
    palm_axis: [0.0, 0.0, 1.0]
    angle_reference: [1.0, 0.0, 0.0]
    palm_frame_id: palm
    publish_annotated: true
