<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of every ceva_ros process on one machine (ROS_AUTOMATIC_DISCOVERY_RANGE
  LOCALHOST, the entry points' default; docs/networking.md). Two settings:

  * Lease. The process's participant announces itself every 0.5 s and is dropped by its peers
    3 s after its last announcement, so that a killed process's writers leave discovery 3 s
    after its death (Fast DDS's default lease is 20 s: a restarted process would see its
    predecessor's writers beside its own that long). A process frozen for less than 3 s
    (SIGSTOP) keeps its place.
  * The data between processes goes over UDP on loopback, not shared memory. Every endpoint
    announces only a UDPv4 127.0.0.1 locator (the port is Fast DDS's well-known user unicast
    port of the participant). A shared-memory writer pushes each sample into the reader
    process's port under a mutex that lives in shared memory; a reader process stopped (or
    killed) while it holds that mutex stops every writer to it, so a frozen MicroAutoBox
    process could freeze the plant emulator with the valve open. Over UDP no process waits
    for another. Discovery traffic keeps Fast DDS's transports (rmw_fastrtps sets shared
    memory and UDP for LOCALHOST); it runs on Fast DDS's own threads, not in a sample loop.
    Nodes of one process still talk in-process.

  The ceva_ros entry points use this file unless FASTRTPS_DEFAULT_PROFILES_FILE names another
  one; with any other discovery range they use fastdds_network.xml (the lease only).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="ceva_ros_participant" is_default_profile="true">
    <rtps>
      <defaultUnicastLocatorList>
        <locator>
          <udpv4>
            <address>127.0.0.1</address>
          </udpv4>
        </locator>
      </defaultUnicastLocatorList>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>3</sec><nanosec>0</nanosec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
