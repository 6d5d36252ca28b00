<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The Fast DDS profile of a VIRDAS-ROS graph on one host: every process loads it unless
  FASTRTPS_DEFAULT_PROFILES_FILE (or FASTDDS_DEFAULT_PROFILES_FILE) names another, or the
  graph spans hosts (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, ROS_STATIC_PEERS: fastdds_graph.xml).
  virdas_ros/ros/dds_profile.py chooses, and sets ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
  with it: for LOCALHOST rmw_fastrtps replaces a profile's transports with its own shared
  memory and UDP ones, for SYSTEM_DEFAULT it leaves transports and discovery to this file.

  Transport: UDPv4 on the loopback interface only, no shared memory, no data-sharing. A process
  killed with SIGKILL leaves Fast DDS's shared-memory segments and port queues behind, and its
  peers could go deaf writing into them (eProsima/Fast-DDS#5469, #5053); a UDP socket goes with
  its process. Discovery: unicast to 127.0.0.1 (participant ports 0..31 of the domain), no
  multicast, so the graph is private to the host. Plain ROS 2 processes on this host (shared
  memory and UDP, LOCALHOST or SUBNET) still talk to these over UDP on 127.0.0.1.

  Timing: as in fastdds_graph.xml (faster rediscovery and repair after a restart;
  docs/reliability.md, "Rediscovery after a restart"). test/ros/test_dds_profile.py checks the
  two files agree.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>virdas_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
        <!-- Participant ports probed by the initial peer 127.0.0.1: up to 32 processes of a
             domain on this host (rmw_fastrtps uses 32 for LOCALHOST too). -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="virdas_graph_participant" is_default_profile="true">
      <rtps>
        <userTransports><transport_id>virdas_udp_loopback</transport_id></userTransports>
        <!-- Without this Fast DDS adds its builtin shared-memory and UDP transports. -->
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>10</sec></leaseDuration>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
            <initialAnnouncements>
              <count>10</count>
              <period><sec>0</sec><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
          <!-- A unicast metatraffic locator given: Fast DDS then opens no multicast one. -->
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="virdas_graph_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
      </times>
      <!-- Data-sharing (AUTOMATIC by default, for plain types such as /clock) maps segments in
           /dev/shm like the shared-memory transport. -->
      <qos><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_writer>
    <data_reader profile_name="virdas_graph_reader" is_default_profile="true">
      <qos><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_reader>
  </profiles>
</dds>
