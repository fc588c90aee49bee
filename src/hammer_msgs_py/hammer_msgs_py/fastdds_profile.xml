<?xml version="1.0" encoding="UTF-8"?>
<!--
  The cell's Fast DDS participant profile on a network (ROS_AUTOMATIC_DISCOVERY_RANGE SUBNET
  or SYSTEM_DEFAULT): every process of the project starts with it (hammer_msgs_py.runtime
  sets FASTRTPS_DEFAULT_PROFILES_FILE unless the user named a profile of their own). Its
  sibling fastdds_profile_localhost.xml is the same for LOCALHOST. Discovery's timing and the
  transport (UDPv4 alone: no shared memory) differ from Fast DDS's defaults; why these and
  what they cost: docs/DEPLOYMENT.md, "Discovery, domains, transports".
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <!-- UDPv4 alone. Fast DDS's shared-memory transport makes a receive thread of a node
           wait, when a new participant (someone's `ros2 topic echo`) matches one of its
           writers, on that participant's own listener thread (the port's health check):
           the control loop stalled 300-350 ms (docs/DEPLOYMENT.md, "The control box beside
           a person's command line"). -->
      <transport_descriptor>
        <transport_id>hammer_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="hammer_cell_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>hammer_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <!-- A participant not heard from for this long is gone: a SIGKILLed node
                 leaves every other node's graph within it (Fast DDS default: 20 s). -->
            <leaseDuration>
              <sec>2</sec>
              <nanosec>0</nanosec>
            </leaseDuration>
            <!-- How often a participant announces itself: eight times a lease, so a live
                 one is not taken for dead when a few announcements are late; and a running
                 participant answers a new one only at its next announcement, so this is
                 what the start-up name check waits for (Fast DDS default: 3 s). -->
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>250000000</nanosec>
            </leaseAnnouncement>
            <!-- A new participant's first announcements (Fast DDS's defaults, written out:
                 the start-up name check counts on them). -->
            <initialAnnouncements>
              <count>5</count>
              <period>
                <sec>0</sec>
                <nanosec>100000000</nanosec>
              </period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
