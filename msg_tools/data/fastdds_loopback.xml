<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile that keeps every participant of the cell on this host:
  shared memory plus UDPv4 bound to 127.0.0.1 only, no builtin transports
  (which would bind every interface), discovery by unicast to loopback peers
  (no multicast socket). Applied by default by every silc_ros / msg_tools
  entry script; see msg_tools/dds.py and README "DDS on loopback" for the opt-out.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>silc_shm</transport_id>
      <type>SHM</type>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>silc_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
      <!-- participant ids probed on the initial peer; the default (4) is too few for a cell plus tools -->
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="silc_loopback" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>silc_shm</transport_id>
        <transport_id>silc_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <!-- processes of a cell start within a few seconds of each other on a loaded host: announce
             for 2 s at start-up and every second after, so a peer that missed the first
             announcements is found within a second instead of the default 3 s period -->
        <discovery_config>
          <initialAnnouncements>
            <count>10</count>
            <period><nanosec>200000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
        </discovery_config>
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
    </rtps>
  </participant>
</profiles>
