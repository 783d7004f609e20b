<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of the graph's processes (the nodes, the orchestrator and
     `flexarm run`; flexarm_ros/ros/dds_profile.py), unless you set
     FASTRTPS_DEFAULT_PROFILES_FILE yourself.
     - A participant announces itself every 250 ms, not every 3 s. A participant does
       not answer a newcomer's announcement with its own, so a node that started after
       another's five initial announcements (0.5 s) learnt of it only at its next
       periodic one: a six-process run waited 1.5-3.5 s for discovery.
     - Reliable writers send a heartbeat every 50 ms, not every 3 s. A reader
       acknowledges only in answer to a heartbeat, so the plant's final wait for its
       readers' acknowledgements (so that no sample is lost when it exits) took up to
       3 s (2.65 s measured on a 0.5 s run). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="flexarm_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="flexarm_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
