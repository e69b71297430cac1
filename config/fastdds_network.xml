<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of ceva_ros processes whose discovery goes past the machine
  (ROS_AUTOMATIC_DISCOVERY_RANGE SUBNET or SYSTEM_DEFAULT; docs/networking.md): the lease of
  fastdds.xml (announce every 0.5 s, dropped 3 s after the last announcement) and Fast DDS's
  own transports, so that the peers on other hosts reach every endpoint. Set
  FASTDDS_BUILTIN_TRANSPORTS=UDPv4 where two "hosts" share one /dev/shm (network namespaces).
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
