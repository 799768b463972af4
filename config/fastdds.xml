<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of team_control (rmw_fastrtps_cpp, Fast DDS 2.x).

  One change from Fast DDS' defaults, for every DataWriter: a reliable writer with
  unacknowledged samples sends a heartbeat every 100 ms instead of every 3 s. A latched
  plan message (/<member>/gains, /team/tube: hundreds of kB) that a reader lost a fragment
  of is then repaired within 0.1 s; with the default a controller that joined late could
  wait 3 s, 6 s, 9 s for its plan (seen with sixteen controllers starting at once). A writer
  whose samples are all acknowledged sends no periodic heartbeat, so the cost is a few
  small messages while a sample is outstanding.

  `team-control fly` gives it to its processes unless FASTRTPS_DEFAULT_PROFILES_FILE or
  FASTDDS_DEFAULT_PROFILES_FILE is set. On real UAVs, export it yourself:
      export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix team_control)/share/team_control/config/fastdds.xml
  The QoS of every topic (reliability, durability, depth) stays the one the nodes ask for.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <publisher profile_name="team_control_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
  </publisher>
</profiles>
