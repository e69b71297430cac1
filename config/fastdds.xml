<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of every ceva_ros process (docs/networking.md): the process's participant
  announces itself every 0.5 s and is dropped by its peers 3 s after its last announcement,
  so that a killed process's writers leave discovery 3 s after its death (Fast DDS's default
  lease is 20 s: a restarted process would see its predecessor's writers beside its own that
  long). A process frozen for less than 3 s (SIGSTOP) keeps its place. The ceva_ros entry
  points use this file unless FASTRTPS_DEFAULT_PROFILES_FILE names another one.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="ceva_ros_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>3</sec><nanosec>0</nanosec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
