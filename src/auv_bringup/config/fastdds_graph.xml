<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS timing for a graph whose processes start together (docs/deployment.md, "Start-up
     and stop"). `auv launch` uses it unless a profile is already set
     (FASTDDS_DEFAULT_PROFILES_FILE / FASTRTPS_DEFAULT_PROFILES_FILE); for nodes started one by
     one the ros2-run way:
       export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/src/auv_bringup/config/fastdds_graph.xml
     Fast DDS's defaults announce a participant 5 times 0.1 s apart, then every 3 s, and send a
     writer's heartbeat every 3 s: a node that starts 0.7 s after another (the autopilot's
     imports) is matched only at the next 3 s announcement, and a node that finishes waits up
     to 3 s for its readers' acknowledgements. Measured on `auv launch sim-time duration 1`:
     12.1 s wall with the defaults, 6.1 s with this file. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="graph_start" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <!-- 3 s of announcements 0.1 s apart, then the default 3 s period takes over -->
          <initialAnnouncements>
            <count>30</count>
            <period><sec>0</sec><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="graph_writer" is_default_profile="true">
    <times>
      <!-- a reliable reader acknowledges on a heartbeat: 0.1 s instead of 3 s -->
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
