<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS: UDPv4 only, no shared memory (docs/deployment.md, "Transport").
     Use it where two "hosts" share one kernel's /dev/shm (network namespaces, containers
     with a shared IPC namespace) so that the traffic between them really takes the network:
       export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/src/auv_bringup/config/fastdds_udp.xml
     Between two real computers Fast DDS takes UDP by itself; this file is not needed there. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>udp_only</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="udp_only" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>udp_only</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <!-- the start-up and stop timing of fastdds_graph.xml (a profile file is used alone) -->
      <builtin>
        <discovery_config>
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
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
