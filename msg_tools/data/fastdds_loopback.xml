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
