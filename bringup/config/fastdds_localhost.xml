<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile bringup gives every node of a LOCALHOST graph (docs/bringup.md, "Network
     exposure" in docs/hardware.md): no socket listens beyond this host. UDP only on 127.0.0.1,
     plus shared memory; no multicast; participants find each other by unicast to 127.0.0.1
     (the ports of participants 0..31 of the domain on this host). bringup runs the nodes with
     ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT so that this file decides: the rmw's own
     LOCALHOST mode adds a wildcard unicast locator, i.e. sockets bound to 0.0.0.0. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>shm</transport_id>
      <type>SHM</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="bringup_localhost" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>udp_loopback</transport_id>
        <transport_id>shm</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
    </rtps>
  </participant>
</profiles>
