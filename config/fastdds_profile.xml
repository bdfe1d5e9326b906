<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile for large images on one machine: shared memory with a segment big enough for a
     4K bgr8 frame (3840x2160x3 = 24.9 MB), UDP on loopback only as the fallback. With Fast DDS's default
     transports most frames above ~0.5 MB are lost under best-effort QoS.
     Use: export FASTRTPS_DEFAULT_PROFILES_FILE=<share>/siamtpn_ros/config/fastdds_profile.xml -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>siamtpn_shm</transport_id>
      <type>SHM</type>
      <segment_size>67108864</segment_size>
      <maxMessageSize>33554432</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>siamtpn_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="siamtpn_large_images" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>siamtpn_shm</transport_id>
        <transport_id>siamtpn_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
