<?xml version="1.0" encoding="UTF-8" ?>
<!--
  dct_sim's Fast DDS profile for discovery on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST;
  dct_sim.rosenv.apply_dds_defaults points FASTDDS_DEFAULT_PROFILES_FILE here unless the user set
  any FASTDDS_*, FASTRTPS_* or RMW_FASTRTPS_* variable). Data goes over shared memory (SHM, listed
  first); discovery over UDP on 127.0.0.1 only, with 4 MiB socket buffers: with the operating
  system's default 208 KiB, four runs at once beside two busy loops lost 12-180 discovery
  datagrams per round (UDP RcvbufErrors), and a participant sometimes never learnt of another's
  writer (one-sided discovery, docs/RELIABILITY.md); with 4 MiB, none were lost.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>dct_sim_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>dct_sim_udp_loopback</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="dct_sim_localhost" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>dct_sim_shm</transport_id>
          <transport_id>dct_sim_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
