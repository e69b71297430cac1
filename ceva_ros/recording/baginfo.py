"""
Bag inspection: the ``ros2 bag info`` summary, a verdict on a bag's state, its metadata, reading.

:func:`inspect_bag` says whether a bag is complete (``ok``) or what is wrong with it (missing,
not a bag, empty, unclosed, truncated, corrupt) and how to repair it (:func:`repair_hint`,
:mod:`ceva_ros.recording.repair`); :func:`bag_info_text` prints what ``ros2 bag info`` prints;
:func:`open_reader` opens a checked bag with ``rosbags``.
"""

import datetime
from pathlib import Path
import sqlite3
import struct

from ceva_ros.checks import one_line
from rosbags.rosbag2 import Reader
import yaml

from .bagio import BagError, human_size
from .mcapscan import scan_mcap


def read_metadata(bag_dir):
    """
    Return the ``rosbag2_bagfile_information`` mapping of ``bag_dir/metadata.yaml``.

    Raises ``BagError`` naming the path when the bag directory is missing, the metadata file is
    missing (the recorder did not close the bag) or is not rosbag2 metadata.
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.exists():
        raise BagError(f'{bag_dir}: missing: no such bag directory')
    if not bag_dir.is_dir():
        raise BagError(f'{bag_dir}: not a bag: a file, not a bag directory')
    path = bag_dir / 'metadata.yaml'
    if not path.is_file():
        if not _storage_files(bag_dir):
            raise BagError(f'{bag_dir}: not a bag: no metadata.yaml and no .mcap or .db3 file')
        raise BagError(f'{bag_dir}: unclosed: no metadata.yaml (the recorder did not close the '
                       f'bag); run `ceva-bench bag repair {bag_dir}`')
    try:
        meta = yaml.safe_load(path.read_text('utf8'))['rosbag2_bagfile_information']
        _check_metadata(meta)
    except (yaml.YAMLError, KeyError, TypeError, ValueError, UnicodeDecodeError) as exc:
        raise BagError(f'{bag_dir}: corrupt: metadata.yaml is not rosbag2 metadata: '
                       f'{one_line(exc)}') from None
    except OSError as exc:
        raise BagError(f'{bag_dir}: corrupt: metadata.yaml cannot be read: '
                       f'{exc.strerror or exc}') from None
    return meta


def _check_metadata(meta):
    """Raise ``KeyError`` / ``TypeError`` / ``ValueError`` unless ``meta`` is usable."""
    int(meta['starting_time']['nanoseconds_since_epoch'])
    int(meta['duration']['nanoseconds'])
    int(meta.get('message_count', 0))
    for t in meta.get('topics_with_message_count') or []:
        tm = t['topic_metadata']
        str(tm['name']), str(tm['type']), int(t['message_count'])
        tm.setdefault('serialization_format', 'cdr')
    files = meta.get('relative_file_paths') or []
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        raise ValueError('relative_file_paths is not a list of file names')


def _storage_files(bag_dir):
    bag_dir = Path(bag_dir)
    return sorted(bag_dir.glob('*.mcap')) + sorted(bag_dir.glob('*.db3'))


#: Verdicts of :func:`inspect_bag`, from the bag that is fine to the ones that are not.
VERDICTS = ('ok', 'missing', 'not a bag', 'empty', 'unclosed', 'truncated', 'corrupt')


class BagInspection:
    """
    What :func:`inspect_bag` found: a verdict, a one-line reason, and the readable content.

    ``verdict`` is one of :data:`VERDICTS`; ``reason`` names the path and what is wrong (empty
    when ``ok``); ``topics`` lists ``(name, type, serialization format, readable messages)``;
    ``metadata`` is the metadata mapping (None when missing or broken); ``start`` / ``end``
    are the first and last readable log times (ns, None without messages).
    """

    def __init__(self, bag_dir):
        """Start with nothing found."""
        self.bag_dir = Path(bag_dir)
        self.verdict = 'ok'
        self.reason = ''
        self.storage = None
        self.storage_id = ''
        self.metadata = None
        self.topics = []
        self.start = None
        self.end = None

    @property
    def ok(self):
        """Return True when the bag is complete and every message is readable."""
        return self.verdict == 'ok'

    @property
    def messages(self):
        """Readable messages of every topic."""
        return sum(t[3] for t in self.topics)

    def fail(self, verdict, reason):
        """Record a verdict (the first one found stays)."""
        if self.verdict == 'ok':
            self.verdict, self.reason = verdict, reason
        return self


def repair_hint(found):
    """Return what to do about a bag that is not ``ok`` (empty when nothing helps)."""
    if found.verdict == 'unclosed':
        return f'`ceva-bench bag repair {found.bag_dir}` writes its metadata'
    if found.verdict in ('truncated', 'corrupt') and found.messages:
        return (f'`ceva-bench bag repair --force {found.bag_dir}` keeps its readable '
                f'{found.messages} messages')
    return ''


def inspect_bag(bag_dir):
    """
    Tell a bag's state apart and count what is readable in it.

    Verdicts: ``missing`` (no such path), ``not a bag`` (a file, or a directory without
    metadata or storage file), ``empty`` (an empty directory, a storage file of 0 bytes, or
    a closed bag of 0 messages), ``unclosed`` (a storage file without ``metadata.yaml``: the
    recorder did not close the bag; ``bag repair`` writes it), ``truncated`` (the storage
    file ends early: fewer messages than the metadata counts, or no MCAP footer), ``corrupt``
    (bytes that cannot be what they claim, broken metadata, counts that disagree), ``ok``.
    Only what a reader can read is counted: a truncated or corrupt file counts its messages
    up to the damage.
    """
    bag_dir = Path(bag_dir)
    out = BagInspection(bag_dir)
    if not bag_dir.exists():
        return out.fail('missing', f'{bag_dir}: missing: no such bag directory')
    if not bag_dir.is_dir():
        hint = ' (give its directory)' if bag_dir.suffix in ('.mcap', '.db3') else ''
        return out.fail('not a bag', f'{bag_dir}: not a bag: a file, not a bag directory{hint}')
    meta_path = bag_dir / 'metadata.yaml'
    files = _storage_files(bag_dir)
    if meta_path.exists():
        try:
            out.metadata = read_metadata(bag_dir)
        except BagError as exc:
            out.fail('corrupt', str(exc))
    elif not files:
        try:
            entries = sorted(p.name for p in bag_dir.iterdir())
        except OSError as exc:
            return out.fail('not a bag', f'{bag_dir}: cannot be listed: {exc.strerror or exc}')
        if not entries:
            return out.fail('empty', f'{bag_dir}: empty: no metadata.yaml and no storage file')
        bags = [n for n in entries if (bag_dir / n).is_dir() and is_bag_like(bag_dir / n)]
        hint = f'; it holds the bag(s) {", ".join(bags[:5])}' if bags else ''
        return out.fail('not a bag', f'{bag_dir}: not a bag: no metadata.yaml and no .mcap or '
                                     f'.db3 file{hint}')
    if out.metadata is not None:
        listed = [bag_dir / f for f in out.metadata.get('relative_file_paths') or []]
        missing = [p.name for p in listed if not p.is_file()]
        if missing:
            return out.fail('truncated', f'{bag_dir}: truncated: the storage file(s) '
                                         f'{", ".join(missing)} listed in metadata.yaml are '
                                         'missing')
        files = listed or files
    if not files:
        return out.fail('corrupt', f'{bag_dir}: corrupt: metadata.yaml lists no storage file')
    if len(files) > 1:
        return out.fail('corrupt', f'{bag_dir}: several storage files '
                                   f'({", ".join(f.name for f in files)}); one is expected')
    out.storage = files[0]
    try:
        if out.storage.suffix == '.db3':
            _inspect_sqlite(out)
        else:
            _inspect_mcap(out)
    except OSError as exc:
        return out.fail('corrupt', f'{out.storage}: cannot be read: {exc.strerror or exc}')
    if out.metadata is None and out.verdict == 'ok':
        out.fail('unclosed', f'{bag_dir}: unclosed: no metadata.yaml (the recorder did not '
                             f'close the bag); {out.messages} readable messages in '
                             f'{out.storage.name}')
    if out.metadata is not None and out.verdict == 'ok':
        listed = {t['topic_metadata']['name']: int(t['message_count'])
                  for t in out.metadata.get('topics_with_message_count') or []}
        readable = {}
        for name, _, _, n in out.topics:
            readable[name] = readable.get(name, 0) + n
        total = int(out.metadata.get('message_count', sum(listed.values())))
        if out.messages < total or any(readable.get(k, 0) < v for k, v in listed.items()):
            out.fail('truncated', f'{bag_dir}: truncated: {out.messages} of the {total} '
                                  f'messages metadata.yaml counts are readable in '
                                  f'{out.storage.name}')
        elif readable != listed:
            out.fail('corrupt', f'{bag_dir}: corrupt: metadata.yaml counts '
                                f'{total} messages, {out.storage.name} holds {out.messages}')
    if out.ok and out.messages == 0:
        out.fail('empty', f'{bag_dir}: empty: the bag holds no messages '
                          f'({len(out.topics)} topic(s) recorded nothing)')
    return out


def is_bag_like(path):
    """Return True when ``path`` is a directory holding metadata or a storage file."""
    return (Path(path) / 'metadata.yaml').is_file() or bool(_storage_files(path))


def _inspect_mcap(out):
    out.storage_id = 'mcap'
    path = out.storage
    size = path.stat().st_size
    if size == 0:
        verdict = 'empty' if out.metadata is None else 'truncated'
        return out.fail(verdict, f'{path}: {verdict}: the storage file is empty (0 bytes)')
    try:
        scan = scan_mcap(path)
    except BagError as exc:
        return out.fail('corrupt', f'{out.bag_dir}: corrupt: {exc}')
    for cid in sorted(scan.channels):
        sid, topic, enc, _meta = scan.channels[cid]
        out.topics.append((topic, scan.schemas.get(sid, ('',))[0], enc, scan.counts.get(cid, 0)))
    out.start, out.end = scan.start, scan.end
    if scan.problem is not None:
        return out.fail('corrupt', f'{path}: corrupt: {scan.problem}; {out.messages} messages '
                                   'readable before it')
    if not scan.complete:
        if out.metadata is None:
            return out  # a killed recorder's file: 'unclosed' (set by the caller)
        if scan.valid_bytes < scan.size or not scan.closed_magic:
            return out.fail('truncated', f'{path}: truncated: the file ends after '
                                         f'{scan.valid_bytes} bytes without the MCAP footer; '
                                         f'{out.messages} messages readable')
    return out


_SQLITE_MAGIC = b'SQLite format 3\x00'


def _inspect_sqlite(out):
    out.storage_id = 'sqlite3'
    path = out.storage
    size = path.stat().st_size
    if size == 0:
        verdict = 'empty' if out.metadata is None else 'truncated'
        return out.fail(verdict, f'{path}: {verdict}: the storage file is empty (0 bytes)')
    with path.open('rb') as f:
        head = f.read(100)
    if not head.startswith(_SQLITE_MAGIC) or len(head) < 100:
        return out.fail('corrupt', f'{path}: corrupt: not an sqlite3 database')
    page_size = struct.unpack_from('>H', head, 16)[0]
    page_size = 65536 if page_size == 1 else page_size
    pages = struct.unpack_from('>I', head, 28)[0]
    if pages and size < pages * page_size:
        return out.fail('truncated', f'{path}: truncated: {size} of its {pages * page_size} '
                                     'bytes are there')
    try:
        conn = sqlite3.connect(f'file:{path}?mode=ro', uri=True)
        try:
            check = conn.execute('PRAGMA quick_check').fetchone()[0]
            if check != 'ok':
                return out.fail('corrupt', f'{path}: corrupt: sqlite3 check: {one_line(check)}')
            rows = conn.execute('SELECT id, name, type, serialization_format FROM topics '
                                'ORDER BY id').fetchall()
            counts = dict(conn.execute(
                'SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id').fetchall())
            out.start, out.end = conn.execute(
                'SELECT MIN(timestamp), MAX(timestamp) FROM messages').fetchone()
        finally:
            conn.close()
    except sqlite3.DatabaseError as exc:
        return out.fail('corrupt', f'{path}: corrupt: {one_line(exc)}')
    out.topics = [(name, msgtype, fmt, counts.get(tid, 0)) for tid, name, msgtype, fmt in rows]
    return out


def _stamp(ns):
    t = datetime.datetime.fromtimestamp(ns // 1_000_000_000)
    day = t.strftime('%b %e %Y %H:%M:%S')
    return f'{day}.{ns % 1_000_000_000:09d} ({ns // 1_000_000_000}.{ns % 1_000_000_000:09d})'


def bag_info_text(bag_dir, inspection=None):
    """
    Return the summary ``ros2 bag info DIR`` prints for a bag (Jazzy layout).

    The counts are what is readable (:func:`inspect_bag`): a truncated or corrupt bag shows
    the messages before the damage, never the metadata's counts. Raises ``BagError`` when
    nothing of the bag can be summarised (missing, not a bag, unreadable).
    """
    found = inspection if inspection is not None else inspect_bag(bag_dir)
    if found.verdict in ('missing', 'not a bag') or found.storage is None:
        raise BagError(found.reason)
    meta = found.metadata or {}
    bag_dir = Path(bag_dir)
    size = sum(f.stat().st_size for f in bag_dir.iterdir() if f.is_file())
    if found.ok:
        start = int(meta['starting_time']['nanoseconds_since_epoch'])
        duration = int(meta['duration']['nanoseconds'])
    else:
        start = found.start or 0
        duration = (found.end - found.start) if found.start is not None else 0
    pad = ' ' * 19
    lines = []
    files = meta.get('relative_file_paths') or [found.storage.name]
    lines.append(f'{"Files:":<19}' + ('\n' + pad).join(files))
    lines.append(f'{"Bag size:":<19}{human_size(size)}')
    lines.append(f'{"Storage id:":<19}{meta.get("storage_identifier", found.storage_id)}')
    lines.append(f'{"ROS Distro:":<19}{meta.get("ros_distro", "")}')
    lines.append(f'{"Duration:":<19}{duration // 1_000_000_000}.{duration % 1_000_000_000:09d}s')
    lines.append(f'{"Start:":<19}{_stamp(start)}')
    lines.append(f'{"End:":<19}{_stamp(start + duration)}')
    lines.append(f'{"Messages:":<19}{found.messages}')
    rows = [f'Topic: {name} | Type: {msgtype} | Count: {n} | Serialization Format: {fmt}'
            for name, msgtype, fmt, n in found.topics]
    lines.append(f'{"Topic information:":<19}' + ('\n' + pad).join(rows))
    lines.append(f'{"Service:":<19}0')
    lines.append(f'{"Service information:":<19}')
    return '\n'.join(lines) + '\n'


def open_reader(bag_dir):
    """Open a bag with rosbags' reader, turning a missing metadata file into a clear error."""
    read_metadata(bag_dir)
    try:
        reader = Reader(Path(bag_dir))
        reader.open()
    except Exception as exc:
        raise BagError(f'cannot open bag {bag_dir}: {exc}') from exc
    return reader
