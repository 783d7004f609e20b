<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of the plant's process (flexarm_ros/ros/dds_profile.py) when the
     discovery range is LOCALHOST: what rmw_fastrtps's LOCALHOST range sets up (Jazzy,
     rmw_fastrtps_shared_cpp/src/participant.cpp: no multicast, a default unicast
     metatraffic locator, a UDPv4 transport reaching 32 participants per host,
     127.0.0.1 as the initial peer) without its shared-memory transport, and with
     graph_dds.xml's announcement and heartbeat periods and NACK suppression.
     Why no shared memory: a reader's process that is stopped (SIGSTOP, a debugger, a
     hung machine) while it holds its port's named mutex blocks a writer that opens
     that port, and the plant stopped stepping with it (a realtime plant caught in a
     futex wait on shared memory while the PD was stopped). Over UDP a stopped reader
     only loses datagrams, and the plant's watchdog acts. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>flexarm_udp</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="flexarm_participant_udp" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>flexarm_udp</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <discovery_config>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
        </discovery_config>
        <metatrafficUnicastLocatorList><locator><udpv4/></locator></metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="flexarm_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
      <nackSupressionDuration><sec>0</sec><nanosec>10000000</nanosec></nackSupressionDuration>
    </times>
  </data_writer>
</profiles>
