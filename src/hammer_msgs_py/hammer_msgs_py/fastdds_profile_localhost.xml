<?xml version="1.0" encoding="UTF-8"?>
<!--
  The cell's Fast DDS participant profile for ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: what
  rmw_fastrtps sets up for LOCALHOST (loopback only, the domain's well-known ports of 32
  participants as initial peers, no multicast) with fastdds_profile.xml's discovery timing
  and transport. rmw replaces a profile's transports for LOCALHOST (with shared memory and
  UDPv4), so hammer_msgs_py.runtime starts the process with this file and
  ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT instead, which leaves the profile as it is.
  test/test_startup_lease.py checks that the two files agree on discovery's timing.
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
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <!-- rmw_fastrtps's for LOCALHOST: up to 32 participants of a domain on the host. -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="hammer_cell_participant_localhost" is_default_profile="true">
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
          <!-- A unicast locator of its own, so Fast DDS makes no multicast one. -->
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
