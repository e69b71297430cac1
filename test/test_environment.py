"""
The environment the entry points give rclpy: LOCALHOST discovery and a Fast DDS profile per range.

On one machine the profile makes every endpoint announce a UDPv4 127.0.0.1 locator only, so
the data between processes never goes through Fast DDS's shared memory (whose mutex a frozen
reader can hold, stopping its writers: ``benchmarks/freezes.py``). With a range past the
machine the profile must not do that: the peers on other hosts could not reach a loopback
locator (``test_multi_machine.py`` runs that case across two network namespaces).
"""

import os
import xml.etree.ElementTree as ET

from ceva_ros.ros import environment
import pytest

NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def _rtps(path):
    root = ET.parse(path).getroot()
    part = root.find('f:participant', NS)
    assert part is not None and part.get('is_default_profile') == 'true'
    return part.find('f:rtps', NS)


def _lease_s(rtps):
    d = rtps.find('f:builtin/f:discovery_config/f:leaseDuration', NS)
    return float(d.find('f:sec', NS).text) + 1e-9 * float(d.find('f:nanosec', NS).text)


@pytest.mark.parametrize('value, name', [
    ('LOCALHOST', 'fastdds.xml'), ('OFF', 'fastdds.xml'), ('localhost', 'fastdds.xml'),
    ('bogus', 'fastdds.xml'),  # rcl reads an unknown range as LOCALHOST
    ('SUBNET', 'fastdds_network.xml'), ('SYSTEM_DEFAULT', 'fastdds_network.xml'),
    ('', 'fastdds_network.xml')])
def test_the_profile_follows_the_discovery_range(value, name):
    env = {'ROS_AUTOMATIC_DISCOVERY_RANGE': value}
    environment.apply_defaults(env)
    assert os.path.basename(env['FASTRTPS_DEFAULT_PROFILES_FILE']) == name


def test_defaults_set_localhost_and_never_override_the_user():
    env = environment.apply_defaults({})
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert os.path.basename(env['FASTRTPS_DEFAULT_PROFILES_FILE']) == 'fastdds.xml'
    mine = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'FASTRTPS_DEFAULT_PROFILES_FILE': '/x.xml'}
    assert environment.apply_defaults(dict(mine)) == mine


def test_the_local_profile_sends_user_data_over_loopback_udp_only():
    rtps = _rtps(environment.dds_profile('LOCALHOST'))
    locators = rtps.findall('f:defaultUnicastLocatorList/f:locator', NS)
    assert len(locators) == 1
    kinds = [child.tag.split('}')[1] for child in locators[0]]
    assert kinds == ['udpv4']
    assert locators[0].find('f:udpv4/f:address', NS).text == '127.0.0.1'
    assert locators[0].find('f:udpv4/f:port', NS) is None  # Fast DDS's well-known port
    assert _lease_s(rtps) == environment.DDS_LEASE_S


def test_the_network_profile_keeps_fast_dds_locators_and_the_lease():
    rtps = _rtps(environment.dds_profile('SUBNET'))
    assert rtps.find('f:defaultUnicastLocatorList', NS) is None
    assert _lease_s(rtps) == environment.DDS_LEASE_S
