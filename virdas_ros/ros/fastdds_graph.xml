<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The Fast DDS profile of a VIRDAS-ROS graph across hosts: every process loads it, unless
  FASTRTPS_DEFAULT_PROFILES_FILE (or FASTDDS_DEFAULT_PROFILES_FILE) names another, when
  ROS_AUTOMATIC_DISCOVERY_RANGE is SUBNET or OFF or ROS_STATIC_PEERS is set
  (virdas_ros/ros/dds_profile.py; one host uses fastdds_loopback.xml).

  Why: with Fast DDS's defaults a node restarted after a crash heard its peers 0.05 to 3.8 s
  after it was built, and a reliable reader matched to a writer could wait up to 3 s (one
  writer heartbeat period) for its first sample. Measured in docs/reliability.md ("Rediscovery
  after a restart"). Only timing is changed here: QoS compatibility, transports and the
  discovery range (ROS_AUTOMATIC_DISCOVERY_RANGE) stay as ROS 2 sets them, so these processes
  talk to any other ROS 2 process. fastdds_loopback.xml repeats these timings.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="virdas_graph_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <!-- A killed peer is forgotten after 10 s (default 20 s); it announces itself every 1 s
                 (default 3 s): peers that were not in a new participant's initial-peer range find
                 it at their next announcement. -->
            <leaseDuration><sec>10</sec></leaseDuration>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
            <!-- A starting participant announces itself 10 times 0.1 s apart (default 5): a loaded
                 peer that misses the first ones still hears a later one. -->
            <initialAnnouncements>
              <count>10</count>
              <period><sec>0</sec><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="virdas_graph_writer" is_default_profile="true">
      <times>
        <!-- A reliable writer's heartbeat every 0.1 s (default 3 s): a sample lost on the way, or the
             gap a newly matched volatile reader must be told of before it delivers anything, is
             repaired within 0.1 s instead of up to 3 s. -->
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
