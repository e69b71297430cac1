"""
The bench records itself: what a process group's nodes publish and take, kept by its sample loop.

Each process group (:mod:`ceva_ros.ros.group`) can keep a :class:`SampleLog`: every output of
its nodes appends the sample it publishes (the bus payload ``(sec, nsec, position, velocity,
effort)``, the same tuple the in-process wires carry) and every DDS subscription of the process
appends the raw CDR bytes it takes from another process. Nothing is decoded or copied on the
1 kHz path, and no DDS reader or process is added to the graph: the report, the bag and the
progress line of a run come from these logs (:mod:`ceva_ros.harness`).

A group of another process writes its log to a file of the run's ``sample_log_dir`` (one file
per process: ``<host node>.<pid>.samples``) as a sequence of pickled chunks, one every
:data:`FLUSH_SAMPLES` samples and a last one when the group has run its ``samples`` (or the
process stops), marked ``done``. A chunk costs about 50 us of the loop; a process killed
between two chunks loses at most the samples since the last one, and a reader takes every
complete chunk (:func:`read_log`), so a truncated file is read up to its last whole chunk.
"""

import gc
import os
import pickle
from typing import Any, Dict, Iterator, List, Optional

#: Samples between two chunks a group writes to its file.
FLUSH_SAMPLES = 250
#: Samples between two collections of Python's youngest generation by a log kept in memory
#: (about 500 young objects: a collection of some 50 us).
YOUNG_SAMPLES = 50


class SampleLog:
    """
    One process group's record of its wires, by sample (see the module docstring).

    ``outputs[key]``: the payloads the group's nodes published on wire ``key``, in publication
    order; ``inputs[key]``: the raw CDR messages the process took from DDS on ``key``.
    ``path``: the file the chunks go to (None: kept in memory only, for an in-process group).
    A file log keeps in memory only what its file does not hold yet: every chunk written is
    dropped from these lists.
    """

    def __init__(self, name: str, path: Optional[str] = None,
                 flush_samples: int = FLUSH_SAMPLES):
        self.name = name
        self.path = path
        self.flush_samples = flush_samples
        self.outputs: Dict[str, list] = {}
        self.inputs: Dict[str, list] = {}
        #: ``'<node> <topic>'`` (or ``'skipped'``) -> the samples at which that cross-process
        #: input was late (its sample ``k - 1`` not there at tick ``k``), or that the group's
        #: clock skipped
        self.gaps: Dict[str, list] = {}
        self._sent: Dict[str, int] = {}
        self._file = None
        self._next_flush: Optional[int] = None
        self.finished = False
        self.chunks = 0
        self._young = 0

    def output(self, key: str) -> list:
        """Return the list an output of wire ``key`` appends its payloads to."""
        return self.outputs.setdefault(key, [])

    def taken(self, key: str) -> list:
        """Return the list a DDS subscription of wire ``key`` appends its raw messages to."""
        return self.inputs.setdefault(key, [])

    def gap(self, label: str) -> list:
        """Return the list the samples of a gap of ``label`` are appended to (late, skipped)."""
        return self.gaps.setdefault(label, [])

    def after_sample(self, k: int) -> None:
        """
        After sample ``k``: write a chunk when :attr:`flush_samples` have run since the last.

        A log kept in memory (an in-process group's) collects Python's youngest generation
        itself every :data:`YOUNG_SAMPLES` samples, right after a sample: its records (about
        ten new tuples a sample) would otherwise fill the generation in about a second, and
        its collection would then pause the 1 kHz loop for 1.5-6 ms at a moment of its own.
        """
        if self.path is None:
            self._young += 1
            if self._young >= YOUNG_SAMPLES:
                self._young = 0
                gc.collect(0)
        nxt = self._next_flush
        if nxt is None:
            self._next_flush = k + self.flush_samples
        elif k >= nxt:
            self._next_flush = k + self.flush_samples
            self.flush()

    def _pending(self) -> Dict[str, Dict[str, list]]:
        chunk: Dict[str, Dict[str, list]] = {'outputs': {}, 'inputs': {}, 'gaps': {}}
        for kind, lists in (('outputs', self.outputs), ('inputs', self.inputs),
                            ('gaps', self.gaps)):
            for key, items in lists.items():
                sent = self._sent.get((kind, key), 0)
                if len(items) > sent:
                    chunk[kind][key] = items[sent:]
                    self._sent[(kind, key)] = len(items)
        return chunk

    def flush(self, meta: Optional[Dict[str, Any]] = None) -> None:
        """Write what was recorded since the last chunk (a file log; in memory: nothing)."""
        if self.path is None:
            return
        chunk = self._pending()
        chunk['name'] = self.name
        chunk['pid'] = os.getpid()
        if meta is not None:
            chunk['meta'] = meta
        if self._file is None:
            self._file = open(self.path, 'ab')
        pickle.dump(chunk, self._file, protocol=pickle.HIGHEST_PROTOCOL)
        self._file.flush()
        self.chunks += 1
        self._release()

    def _release(self) -> None:
        """
        Drop what the file holds now, in place (the appenders keep their lists).

        A file log holds in memory only the samples since its last chunk, so a long run's
        process does not grow. It also keeps the run's records out of Python's garbage
        collector: a young generation filled with a second of records took a 1.5-6 ms
        collection pause in the 1 kHz loop, about once a second (docs/benchmarks.md).
        """
        for kind, lists in (('outputs', self.outputs), ('inputs', self.inputs),
                            ('gaps', self.gaps)):
            for key, items in lists.items():
                sent = self._sent.get((kind, key), 0)
                if sent:
                    del items[:sent]
                    self._sent[(kind, key)] = 0

    def finish(self, **meta) -> None:
        """Write the last chunk, marked ``done`` with ``meta`` (once; later calls do nothing)."""
        if self.finished:
            return
        self.finished = True
        self.flush(dict(meta, done=True))
        if self._file is not None:
            self._file.close()
            self._file = None

    def close(self, **meta) -> None:
        """Write what is left, marked not ``done`` (the process stops before its last sample)."""
        if self.finished or self.path is None:
            return
        self.flush(dict(meta, done=False))
        if self._file is not None:
            self._file.close()
            self._file = None


def chunks(path: str) -> Iterator[Dict[str, Any]]:
    """Yield every complete chunk of a log file (a truncated last chunk is left out)."""
    with open(path, 'rb') as f:
        while True:
            try:
                yield pickle.load(f)
            except (EOFError, pickle.UnpicklingError, ValueError, AttributeError,
                    ImportError, IndexError, MemoryError):
                return


class LogReader:
    """
    Follows the log files of one run's directory as the groups write them.

    :meth:`update` reads the chunks that are complete now (each file read on from where it
    stood); ``outputs`` / ``inputs`` hold every sample read so far, by wire, as the groups
    wrote them; ``done`` names the processes (file names) whose last chunk came.
    """

    def __init__(self, directory: str):
        self.directory = directory
        self.outputs: Dict[str, list] = {}
        self.inputs: Dict[str, list] = {}
        self.gaps: Dict[str, list] = {}  # (SampleLog.gaps, of every group)
        self.meta: Dict[str, Dict[str, Any]] = {}
        self.done: Dict[str, Dict[str, Any]] = {}
        self._offsets: Dict[str, int] = {}
        self.names: Dict[str, str] = {}

    def files(self) -> List[str]:
        """Return the log files of the directory."""
        try:
            return sorted(f for f in os.listdir(self.directory) if f.endswith('.samples'))
        except FileNotFoundError:
            return []

    def update(self) -> int:
        """Read every chunk completed since the last call; return how many."""
        n = 0
        for fname in self.files():
            path = os.path.join(self.directory, fname)
            off = self._offsets.get(fname, 0)
            try:
                size = os.path.getsize(path)
            except OSError:
                continue
            if size <= off:
                continue
            with open(path, 'rb') as f:
                f.seek(off)
                while True:
                    pos = f.tell()
                    try:
                        chunk = pickle.load(f)
                    except (EOFError, pickle.UnpicklingError, ValueError, AttributeError,
                            ImportError, IndexError, MemoryError):
                        self._offsets[fname] = pos  # a chunk still being written: later
                        break
                    self._take(fname, chunk)
                    n += 1
        return n

    def _take(self, fname: str, chunk: Dict[str, Any]) -> None:
        self.names[fname] = chunk.get('name', fname)
        for kind, into in (('outputs', self.outputs), ('inputs', self.inputs),
                           ('gaps', self.gaps)):
            for key, items in chunk.get(kind, {}).items():
                into.setdefault(key, []).extend(items)
        meta = chunk.get('meta')
        if meta is not None:
            self.meta[fname] = meta
            if meta.get('done'):
                self.done[fname] = meta

    def add(self, log: SampleLog) -> None:
        """Take an in-memory log (the in-process group) as it stands."""
        for kind, into in (('outputs', self.outputs), ('inputs', self.inputs),
                           ('gaps', self.gaps)):
            for key, items in getattr(log, kind).items():
                into.setdefault(key, []).extend(items)
