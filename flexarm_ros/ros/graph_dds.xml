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
       3 s (2.65 s measured on a 0.5 s run).
     - A reliable writer suppresses a reader's NACKs of a sample for 10 ms after it sent
       it, not for 0 ms. At 0 its event thread woke once per sample sent to each reader
       to end that suppression (StatefulWriter::perform_nack_supression, perf): in a
       grouped lockstep run 20400 wake-ups a second in the plant's process and 9800 in
       the controllers', 12 and 11 % of a CPU, with the plant's thread preempted
       19900 times a second. At 10 ms: 2010 and 1435 wake-ups, 4.0 and 4.4 %, 2170
       preemptions; 10 s of grouped pd_appf took 1.48-1.76 s of system time against
       2.17-2.98 s (four runs each, taking turns, 2026-12-24); 30 s realtime grouped
       runs at 1 kHz under SCHED_FIFO 80 + mlockall missed 391, 891 and 471 deadlines of
       30000 against 1385, 2116 and 690 (with the plant pinned to CPU 0 and the rest to
       1: 54, 192, 38 against 62, 164, 49). A NACK that comes within
       the 10 ms (a lost datagram: none on the loopback unless a socket buffer
       overflows) is answered after the writer's next heartbeat, within 50 ms. -->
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
      <nackSupressionDuration><sec>0</sec><nanosec>10000000</nanosec></nackSupressionDuration>
    </times>
  </data_writer>
</profiles>
