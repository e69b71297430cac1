"""
Per-cycle marks of late and skipped samples: the report says which cycles real time touched.

``late_inputs`` of a cycle counts the cross-process inputs that were late at a sample of it
(and the samples a group skipped). The marks come from the groups' sample records; the
nodes count the same late samples independently on /diagnostics, and both must agree.
"""

from ceva_ros.core.bench import Scenario
from ceva_ros.harness import Graph
from ceva_ros.harness.report import mark_gaps


def test_mark_gaps_counts_the_marks_inside_each_cycle_span():
    ts = 1e-3
    cyc = [{'command_open_s': 0.100}, {'command_open_s': 0.220}, {'command_open_s': 0.340}]
    gaps = {'a x': [99, 100, 219], 'b y': [220, 221], 'g skipped': [500, 501, 502]}
    mark_gaps(cyc, gaps, ts)
    assert [c['late_inputs'] for c in cyc] == [2, 2, 3]  # 99 is before the first cycle


def test_lockstep_marks_no_cycle_and_real_time_marks_what_the_nodes_counted():
    sc = Scenario(oil_temp_c=40.0, cycles=6, controller='paper-sensorless')
    with Graph(sc, 'lockstep', 'bench') as g:
        g.run()
        report = g.report()
    assert [c['late_inputs'] for c in report['cycles']] == [0] * 6
    assert report['summary']['cycles_with_late_inputs'] == []
    with Graph(sc, 'realtime', 'bench') as g:
        g.run()
        report = g.report()
        gaps = g.gaps()
    counted = dict(report['summary']['late_samples_by_input'])
    marked = {f'/ceva/{label}': len(ks) for label, ks in gaps.items()
              if not label.endswith('skipped') and ks}
    assert marked == counted  # the records and the nodes' own counters agree
    # the hold policy: every late input held a sample at least one sample old
    ages = report['summary']['held_age_max_samples_by_input']
    assert set(ages) == {k for k, n in counted.items() if n} and all(a >= 1 for a in ages.values())
    cyc = report['cycles']
    assert report['summary']['cycles_with_late_inputs'] == [
        c['cycle'] for c in cyc if c['late_inputs']]
    inside = sum(c['late_inputs'] for c in cyc)
    skipped = sum(len(ks) for label, ks in gaps.items() if label.endswith('skipped'))
    assert inside <= sum(counted.values()) + skipped
