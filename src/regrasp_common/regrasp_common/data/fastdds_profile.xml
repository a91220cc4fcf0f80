<?xml version="1.0" encoding="UTF-8" ?>
<!--
  regrasp's default Fast DDS participant profile (regrasp_common.ros_env.ensure_loopback
  points FASTRTPS_DEFAULT_PROFILES_FILE here unless the user set a profile file).

  Only the period of the participants' discovery announcements changes: 0.5 s instead of
  Fast DDS's 3 s. With ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST a participant's initial
  peers are the ports of participant ids 0-3 on 127.0.0.1 (Fast DDS's
  s_maximumInitialPeersRange). A graph of five nodes and a client has ids 0-5, and one
  with id 4 or 5 was found by the others only at their next periodic announcement: up to
  3 s late, in about half of the graph start-ups (docs/architecture.md, "Start-up").
  Transports, peers and the discovery range stay rmw_fastrtps's (loopback only).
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
