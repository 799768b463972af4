<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of team_control (rmw_fastrtps_cpp, Fast DDS 2.x).

  Two changes from Fast DDS' defaults:

  1. Every DataWriter: a reliable writer with unacknowledged samples sends a heartbeat
     every 100 ms instead of every 3 s. A latched plan message (/<member>/gains,
     /team/tube: hundreds of kB) that a reader lost a fragment of is then repaired within
     0.1 s; with the default a controller that joined late could wait 3 s, 6 s, 9 s for its
     plan (seen with sixteen controllers starting at once). A writer whose samples are all
     acknowledged sends no periodic heartbeat, so the cost is a few small messages while a
     sample is outstanding.
  2. Every participant: a new participant announces itself 20 times, 150 ms apart (its
     first 3 s), instead of 5 times, 100 ms apart. A flight starts its processes together;
     while they start, the two cores are busy and a participant's UDP receive buffer
     overflows (the kernel counted 30-300 dropped datagrams per flight here). A participant
     whose five announcements were all dropped by a peer was found by it only at its next
     periodic announcement, 3 s later: start-up of a 16-member flight (composed) took
     4.7-5.4 s in 7 of 32 runs, ~2 s in the others; with 20 announcements over 4.7 s in
     3 of 41 runs (4.8-4.9 s): rarer, not gone. The periodic announcement stays every 3 s.

  `team-control fly` gives it to its processes unless FASTRTPS_DEFAULT_PROFILES_FILE or
  FASTDDS_DEFAULT_PROFILES_FILE is set. On real UAVs, export it yourself:
      export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix team_control)/share/team_control/config/fastdds.xml
  The QoS of every topic (reliability, durability, depth) stays the one the nodes ask for.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="team_control_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>20</count>
            <period>
              <sec>0</sec>
              <nanosec>150000000</nanosec>
            </period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <publisher profile_name="team_control_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
  </publisher>
</profiles>
