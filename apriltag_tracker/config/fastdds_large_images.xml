<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile for graphs that move camera images (docs/calibration.md, "Image
     transport"): a shared-memory transport whose segment holds whole 640x480 images, so
     best-effort frames are not lost in fragments. Give it to every process of the graph:
     FASTRTPS_DEFAULT_PROFILES_FILE=apriltag_tracker/config/fastdds_large_images.xml -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
      <maxMessageSize>4194304</maxMessageSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="shm_participant" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>shm_large</transport_id></userTransports>
      <useBuiltinTransports>true</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
