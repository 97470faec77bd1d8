<?xml version="1.0" encoding="UTF-8"?>
<!--
  The Fast DDS participant settings every dualarm process starts with (dds.py sets
  FASTRTPS_DEFAULT_PROFILES_FILE to this file unless you named a profile file yourself).

  Lease: a participant that stops announcing itself for 2 s is gone (Fast DDS's default
  is 20 s). A node killed outright (kill -9) leaves its endpoints in every other
  participant's graph until its lease runs out: with 20 s, a controller restarted at
  once was taken for a second graph and locked out for about 20 s. Announcements every
  0.5 s keep four in each lease. Only the lease changes here: transports and the
  discovery range (ROS_AUTOMATIC_DISCOVERY_RANGE) are rmw's, as without this file.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="dualarm_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>2</sec><nanosec>0</nanosec></leaseDuration>
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
