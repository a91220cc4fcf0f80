<?xml version="1.0" encoding="UTF-8" ?>
<!--
  regrasp's default Fast DDS participant profile (regrasp_common.ros_env.ensure_loopback
  points FASTRTPS_DEFAULT_PROFILES_FILE here unless the user set a profile file).

  Only the period of the participants' discovery announcements changes: 0.5 s instead of
  Fast DDS's 3 s. Six graph start-ups with it took 3.5-4.6 s until every node was seen
  ready; six without it, 6.5-7.5 s in five (one or two nodes found only at the next
  periodic announcement; docs/architecture.md, "Discovery: the Fast DDS profile").
  Transports, peers and the discovery range stay rmw_fastrtps's (loopback only). For
  LOCALHOST, rmw_fastrtps 8.4 sets them itself, a shared-memory and a UDPv4 transport,
  whatever a profile says (docs/reliability.md, "A killed node can deafen its peers").
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="regrasp_participant" is_default_profile="true">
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
