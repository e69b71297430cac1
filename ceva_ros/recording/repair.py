"""
Repair of a bag left by a killed recorder or run (``ceva-bench bag repair``).

For MCAP, the storage file is scanned up to its last complete record
(:func:`ceva_ros.recording.mcapscan.scan_mcap`) and rewritten as a complete MCAP file with the
recovered schemas, channels (offered QoS, type hash) and messages, and the missing
``metadata.yaml`` is written. For sqlite3 the committed rows are counted and only the metadata
is written.
"""

import os
from pathlib import Path
import sqlite3

from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

from .bagio import BagError, BagWriter, write_metadata
from .mcapscan import scan_mcap


def _storage_file(bag_dir):
    bag_dir = Path(bag_dir)
    files = sorted(bag_dir.glob('*.mcap')) + sorted(bag_dir.glob('*.db3'))
    if not files:
        raise BagError(f'{bag_dir} holds no .mcap or .db3 storage file')
    if len(files) > 1:
        raise BagError(f'{bag_dir} holds several storage files: {[f.name for f in files]}')
    return files[0]


def repair_bag(bag_dir, force=False, keep_original=False):
    """
    Write the missing ``metadata.yaml`` of ``bag_dir`` from its storage file.

    MCAP: a file without summary (recorder killed) is rewritten complete from the scan; the
    original is kept as ``<file>.orig`` with ``keep_original``. Returns a dict with
    ``topics`` (name -> count), ``messages``, ``rewritten`` and ``storage``. With a metadata file
    present, nothing is done unless ``force``.
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise BagError(f'{bag_dir} is not a directory')
    if (bag_dir / 'metadata.yaml').exists() and not force:
        raise BagError(f'{bag_dir}/metadata.yaml exists; nothing to repair (use --force)')
    storage = _storage_file(bag_dir)
    if storage.suffix == '.db3':
        return _repair_sqlite(bag_dir, storage)
    return _repair_mcap(bag_dir, storage, keep_original)


def _qos_list(text):
    return dump_qos_v9(parse_qos(text)) if text else []


def _repair_mcap(bag_dir, storage, keep_original):
    scan = scan_mcap(storage, keep_messages=True)
    rewritten = False
    if not scan.complete or scan.problem is not None:
        tmp_dir = bag_dir / '.repair'
        if tmp_dir.exists():
            import shutil
            shutil.rmtree(tmp_dir)
        writer = BagWriter(tmp_dir, 'mcap')
        writer.open()
        conns = {}
        for cid in sorted(scan.channels):
            sid, topic, enc, meta = scan.channels[cid]
            name, _, msgdef = scan.schemas.get(sid, ('', '', ''))
            conns[cid] = writer.add_connection(
                topic, name, msgdef=msgdef, rihs01=meta.get('topic_type_hash') or 'RIHS01_',
                serialization_format=enc,
                offered_qos_profiles=parse_qos(meta.get('offered_qos_profiles', '')))
        for cid, stamp, data in sorted(scan.messages, key=lambda m: m[1]):
            if cid in conns:
                writer.write(conns[cid], stamp, data)
        writer.close()
        new_file = tmp_dir / f'{tmp_dir.name}.mcap'
        if keep_original:
            storage.rename(storage.with_name(storage.name + '.orig'))
        os.replace(new_file, storage)
        (tmp_dir / 'metadata.yaml').unlink()
        tmp_dir.rmdir()
        rewritten = True
    topics = []
    for cid in sorted(scan.channels):
        sid, topic, enc, meta = scan.channels[cid]
        name = scan.schemas.get(sid, ('',))[0]
        topics.append((topic, name, enc, _qos_list(meta.get('offered_qos_profiles', '')),
                       meta.get('topic_type_hash', ''), scan.counts.get(cid, 0)))
    start = scan.start or 0
    duration = (scan.end - scan.start) if scan.start is not None else 0
    write_metadata(bag_dir, 'mcap', storage.name, start, duration, topics)
    return {'storage': 'mcap', 'rewritten': rewritten,
            'topics': {t[0]: t[5] for t in topics}, 'messages': sum(t[5] for t in topics)}


def _repair_sqlite(bag_dir, storage):
    try:
        conn = sqlite3.connect(str(storage))
        rows = conn.execute(
            'SELECT id, name, type, serialization_format, offered_qos_profiles, '
            'type_description_hash FROM topics ORDER BY id').fetchall()
        counts = dict(conn.execute(
            'SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id').fetchall())
        start, end = conn.execute('SELECT MIN(timestamp), MAX(timestamp) FROM messages').fetchone()
        conn.close()
    except sqlite3.DatabaseError as exc:
        raise BagError(f'cannot read {storage}: {exc}') from exc
    topics = [(name, msgtype, fmt, _qos_list(qos), rihs01, counts.get(tid, 0))
              for tid, name, msgtype, fmt, qos, rihs01 in rows]
    write_metadata(bag_dir, 'sqlite3', storage.name, start or 0,
                   (end - start) if start is not None else 0, topics)
    return {'storage': 'sqlite3', 'rewritten': False,
            'topics': {t[0]: t[5] for t in topics}, 'messages': sum(t[5] for t in topics)}
