<?xml version="1.0" encoding="UTF-8" ?>
<!-- The Fast DDS participant profile every process of the graph gets (fes_launch.processes.ros_env
     sets FASTRTPS_DEFAULT_PROFILES_FILE to this file unless the environment names one already).

     One setting: a participant repeats its discovery announcement (SPDP) every 0.5 s instead of
     Fast DDS's 3 s. Processes that start together on one machine miss each other's five initial
     announcements (100 ms apart) when one is still importing, and then wait for the periodic one:
     fes-launch saw its nodes' first /diagnostics 2-3 s after they were ready, graph up after
     4.2-4.7 s; with 0.5 s, 2.0-2.2 s (docs/GRAPH.md, "Start-up"). The cost is one announcement of a
     few hundred bytes per participant and peer every 0.5 s. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="fes_graph" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>500000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
