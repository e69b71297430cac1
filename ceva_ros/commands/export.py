"""
``ceva-bench export BAG --csv DIR``: one CSV file per topic, message fields flattened.

Columns: ``timestamp`` (bag receive time, ns), then every field of the message flattened
(``header.stamp.sec``, ``name[0]``, ``position[0]``, ...). A file is named after its topic
(``/valve/state`` -> ``valve__state.csv``). Long exports report progress on stderr.
"""

import csv
from pathlib import Path
import sys
import time


def csv_name(topic):
    """Return the CSV file name of a topic (``/a/b`` -> ``a__b.csv``)."""
    return topic.strip('/').replace('/', '__') + '.csv'


def export_csv(bag_dir, out_dir, topics=None, progress=None, valve=None):
    """
    Write one CSV per topic of ``bag_dir`` into ``out_dir``; return ``{topic: rows}``.

    ``progress(done, total)`` is called about once a second. ``valve``: an engine's bag, one
    valve of it: only the signals with a joint of that name, reduced to its joints
    (:func:`ceva_ros.recording.msgconv.select_joints`); BagError when no topic has it.
    """
    from ceva_ros.recording.msgconv import csv_cell, flatten, select_joints
    from ceva_ros.recording.bagio import BagError
    from ceva_ros.recording.reading import decode, messages, open_any
    out_dir = Path(out_dir)
    reader = open_any(bag_dir)
    files, writers, headers, ragged, counts = {}, {}, {}, {}, {}
    try:
        names = {c.topic for c in reader.connections}
        unknown = sorted(set(topics or ()) - names)
        if unknown:
            raise BagError(f'--topic {unknown[0]}: not in bag {bag_dir} (topics: '
                           f'{", ".join(sorted(names)) or "none"})')
        out_dir.mkdir(parents=True, exist_ok=True)
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        total = sum(c.msgcount for c in conns)
        done = 0
        last = time.monotonic()
        for conn, stamp, data in messages(reader, bag_dir, conns):
            try:
                decoded = decode(reader, data, conn.msgtype)
            except BagError as exc:
                raise BagError(f'{bag_dir}: {conn.topic}: message {counts.get(conn.topic, 0)}: '
                               f'{exc}') from None
            if valve is not None:
                try:
                    decoded = select_joints(decoded, valve)
                except KeyError:
                    done += 1
                    continue  # (a topic without that valve: not exported)
            row = [('timestamp', stamp)] + flatten(decoded)
            topic = conn.topic
            if topic not in writers:
                f = open(out_dir / csv_name(topic), 'w', newline='')
                files[topic] = f
                writers[topic] = csv.writer(f)
                headers[topic] = [c for c, _ in row]
                writers[topic].writerow(headers[topic])
                counts[topic] = 0
            if topic in ragged or [c for c, _ in row] != headers[topic]:
                ragged.setdefault(topic, []).append(dict(row))
            else:
                writers[topic].writerow([csv_cell(v) for _, v in row])
            counts[topic] += 1
            done += 1
            if progress is not None and time.monotonic() - last >= 1.0:
                last = time.monotonic()
                progress(done, total)
        if progress is not None:
            progress(done, total)
    finally:
        reader.close()
        for f in files.values():
            f.close()
    for topic, extra in ragged.items():
        _rewrite_ragged(out_dir / csv_name(topic), headers[topic], extra)
    if valve is not None and not counts:
        raise BagError(f'--valve {valve}: no topic of {bag_dir} has a joint of that name '
                       '(an engine bag names its valves cyl<i>_<intake|exhaust><j>)')
    return counts


def _rewrite_ragged(path, header, extra):
    """Rewrite a CSV whose later messages had other fields (sequence lengths changed)."""
    from ceva_ros.recording.msgconv import csv_cell
    with open(path, newline='') as f:
        rows = list(csv.DictReader(f))
    columns = list(header)
    for row in extra:
        for c in row:
            if c not in columns:
                columns.append(c)
    with open(path, 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=columns, restval='')
        w.writeheader()
        w.writerows(rows)
        w.writerows({k: csv_cell(v) for k, v in row.items()} for row in extra)


def _run(args):
    from ceva_ros.checks import one_line
    from ceva_ros import checks
    from ceva_ros.recording.bagio import BagError
    prog = 'ceva-bench export'

    def progress(done, total):
        pct = 100.0 * done / total if total else 100.0
        print(f'export: {pct:5.1f} % ({done}/{total} messages)', file=sys.stderr, flush=True)

    try:
        topics = [checks.topic_name('--topic', t) for t in args.topic or ()] or None
        checks.output_dir('--csv', args.csv)
        checks.not_inside('--csv', args.csv, 'BAG', args.bag)
    except checks.ArgumentRefused as exc:
        return checks.refuse(prog, exc)
    try:
        counts = export_csv(args.bag, args.csv, topics=topics,
                            progress=None if args.quiet else progress, valve=args.valve)
    except BagError as exc:
        print(f'{prog}: error: {one_line(exc)}', file=sys.stderr)
        return 1
    except OSError as exc:
        print(f'{prog}: error: --csv {args.csv}: cannot write: '
              f'{one_line(exc.strerror or exc)}', file=sys.stderr)
        return 1
    for topic in sorted(counts):
        print(f'{Path(args.csv) / csv_name(topic)}: {counts[topic]} rows')
    return 0


def add_parser(sub):
    """Register the subcommand."""
    p = sub.add_parser('export', help='export a bag to one CSV file per topic')
    p.add_argument('bag', help='bag directory')
    p.add_argument('--csv', required=True, metavar='DIR', help='directory for the CSV files')
    p.add_argument('--topic', action='append', help='export only this topic (repeatable)')
    p.add_argument('--quiet', action='store_true', help='no progress on stderr')
    p.add_argument('--valve', metavar='VALVE',
                   help="an engine's bag: only this valve's joints (e.g. cyl2_intake1)")
    p.set_defaults(func=_run)
