<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of `flexarm replay`'s own process (flexarm_ros/ros/dds_profile.py):
     its reliable writers send a heartbeat every 1 ms, so that a reader's acknowledgement,
     which answers a heartbeat, comes within about a millisecond, not at the default
     period (the wait for acknowledgements between two batches of a fast replay took
     about 1 s each without it). It announces itself every 250 ms, as the graph's
     processes do (graph_dds.xml). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="flexarm_replay_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="flexarm_replay_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>1000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
