"""
A process group: the bench nodes of one process, one sample clock, in-process wires.

ROS 2 composition for a 1 kHz bench: the graph's six nodes are partitioned into processes
(``one``: all six, ``bench``: the emulated hardware and the MicroAutoBox side, ``each``: one
per node, or any partition; see :mod:`ceva_ros.nodes.registry`). Inside a process, one
:class:`ProcessGroup` ticks every member for sample ``k`` (:meth:`ProcessGroup.run_sample`),
then delivers what they published on its :class:`ceva_ros.ros.bus.LocalBus`; between processes
the same signals travel through DDS with the same stamps. Its sample clock
(:mod:`ceva_ros.ros.timesource`) is chosen once, by the group's ``lockstep`` parameter.

Members are named by the blocks of :mod:`ceva_ros.core.wiring` they stand for, so that an
input knows whether its producer is in-process (bus) or not (DDS): a block that no member
stands for (a user's own node in another process) is reached through DDS.
"""

from typing import Dict, Iterable, List, Optional, Tuple

from ceva_ros.core.topology import (cable_name, cable_of, cable_wires, outputs_of,
                                    parse_groups, wire, WIRES)

#: The parameters of the process group (every member must agree).
GROUP_PARAMS = ('Ts', 'lockstep', 'start_sample', 'samples', 'lockstep_window',
                'publish_clock', 'spin_margin_s', 'max_catch_up_samples', 'input_wait_s',
                'lead_s', 'cable_layout')


class ProcessGroup:
    """
    The nodes of one process and their sample clock (see the module docstring).

    ``members``: the block names the group's nodes stand for (decides bus or DDS per input).
    ``private``: a group of one made by a node built without a group (it starts itself).
    ``presets``: layout name -> groups of blocks, for the ``cable_layout`` parameter.
    Build the nodes with ``group=``, then call :meth:`start`.
    """

    def __init__(self, members: Iterable[str] = (), private: bool = False,
                 presets: Optional[Dict[str, Tuple[Tuple[str, ...], ...]]] = None):
        from ceva_ros.ros.bus import LocalBus
        self.members = frozenset(members)
        self.private = private
        self.bus = LocalBus()
        self.nodes: list = []
        self.clock = None
        self.pace: list = []
        self.dds_inputs: list = []
        #: resolved topic -> (DDS subscription, the handlers of this process's inputs of it)
        self.subscriptions: dict = {}
        self._polling = False
        self._start_at: Optional[float] = None
        #: what the group's nodes publish and take, by sample (:mod:`ceva_ros.ros.samplelog`)
        self.sample_log = None
        #: ``(output, its linked inputs)``: in-process wires handed over by value (:meth:`relink`)
        self.links: tuple = ()
        self._track_links = False
        self.presets = dict(presets or {})
        #: the layout's groups and this one's (``cable_layout``; () without cables)
        self._plan: Optional[tuple] = None
        #: this group's cable (:class:`ceva_ros.ros.cable.CableOut`; None: none)
        self.cable_out = None
        #: the other groups' cables taken here, by topic name
        self.cables_in: dict = {}

    # -- building -------------------------------------------------------------------------------
    def produces(self, key: str) -> bool:
        """Return True when a member produces wire ``key`` (an in-process input)."""
        w = wire(key)
        return w is not None and w.producer in self.members

    def add(self, node) -> None:
        """Register a member node (its constructor does)."""
        if any(n.fqn == node.fqn for n in self.nodes):
            raise ValueError(f'node {node.fqn} twice in one process group')
        self.nodes.append(node)

    def cable_plan(self, node) -> tuple:
        """
        Return ``(layout groups, this group)`` of the ``cable_layout`` parameter, () for none.

        ``node``: the member asking (its parameters give the layout; every member must agree).
        A process whose nodes are in no group of the layout (a user's node of its own) is
        outside it: this group is ``()``, it has no cable and takes the wires' own topics.
        Raises ValueError naming the parameter when the layout is bad or splits this process.
        """
        if self._plan is None:
            text = str(node.params.get('cable_layout', '') or '').strip()
            if not text:
                self._plan = ()
                return self._plan
            try:
                groups = parse_groups(text, self.presets)
            except ValueError as exc:
                raise ValueError(f'parameter cable_layout: {exc}') from None
            own = [g for g in groups if self.members <= set(g)]
            if not own and any(self.members & set(g) for g in groups):
                raise ValueError(f'parameter cable_layout={text!r}: it splits the nodes of '
                                 f'this process ({", ".join(sorted(self.members))}) across '
                                 'groups')
            self._plan = (groups, tuple(own[0]) if own else ())
        return self._plan

    def cabled(self, node, key: str) -> bool:
        """Return True when this group sends wire ``key`` to the other groups on its cable."""
        plan = self.cable_plan(node)
        return bool(plan) and key in cable_wires(*plan)

    def own_topic_readers(self, node, key: str, consumers) -> bool:
        """
        Return True when a consumer in another process takes wire ``key`` from its own topic.

        Every consumer outside this group does, unless the group sends the wire on its cable;
        then only a block in no group of the layout (a user's node of its own) does.
        """
        outside = [c for c in consumers if c not in self.members]
        if outside and self.cabled(node, key):
            held = {b for g in self.cable_plan(node)[0] for b in g}
            outside = [c for c in outside if c not in held]
        return bool(outside)

    def cable_in(self, node, inp):
        """
        Feed cross-process input ``inp`` from its producer group's cable; None: not on one.

        One :class:`ceva_ros.ros.cable.CableIn` (one DDS subscription) per cable and process.
        """
        plan = self.cable_plan(node)
        producer = cable_of(plan[0], inp.topic.key) if plan and plan[1] else None
        if producer is None or producer == plan[1]:
            return None
        from ceva_ros.ros.cable import CableIn
        cable = self.cables_in.get(cable_name(producer))
        if cable is None:
            cable = CableIn(self, node, producer, cable_wires(plan[0], producer))
            self.cables_in[cable_name(producer)] = cable
        cable.add(inp)
        return cable

    def _make_cable_out(self) -> None:
        """Build this group's cable from its members' outputs (at start)."""
        plan = self.cable_plan(self.host)
        keys = cable_wires(*plan) if plan else ()
        if not keys:
            return
        from ceva_ros.ros.cable import CableOut
        outs = {}
        for node in self.nodes:
            for key, out in node.outputs.items():
                if key in keys:
                    outs[key] = out
        missing = [k for k in keys if k not in outs]
        if missing:
            raise ValueError(f'parameter cable_layout: this process publishes no '
                             f'{", ".join(missing)} for its cable')
        self.cable_out = CableOut(self.host, plan[1], keys, [outs[k] for k in keys])

    def dds_subscribe(self, node, topic, resolved: str, raw: bool, handler,
                      record: bool = True):
        """
        Subscribe ``handler`` to a topic of another process: one subscription per topic.

        The first input of the topic creates it (on its node, with the topic's QoS); the others
        of the process share it, each handler getting every message. ``record``: the sample
        log keeps the raw messages taken (a cable's are not: its producer records its wires).
        """
        entry = self.subscriptions.get(resolved)
        if entry is None:
            handlers: list = []
            # [subscription, handlers, wire key, the sample log's list of its raw messages]
            entry = [None, handlers, topic.key if raw and record else None, None]

            def deliver(msg, handlers=handlers, entry=entry):
                # every input of the process gets the message before anything runs on it
                # (a sample run in between would poll the next message into some inputs
                # ahead of this one)
                rec = entry[3]
                if rec is not None:
                    rec(msg)
                polling, self._polling = self._polling, True
                try:
                    for h in handlers:
                        h(msg)
                finally:
                    self._polling = polling
                self.input_arrived()
            entry[0] = node.create_subscription(topic.msg_type, topic.name, deliver,
                                                node.mode.sub_qos(topic), raw=raw)
            self.subscriptions[resolved] = entry
            if self.sample_log is not None and entry[2] is not None:
                entry[3] = self.sample_log.taken(topic.key).append
        entry[1].append(handler)
        return entry[0]

    def keep_log(self, log) -> None:
        """
        Record the group's wires in ``log`` (a :class:`ceva_ros.ros.samplelog.SampleLog`).

        Every output of the members appends what it publishes, every DDS subscription of the
        process (raw) what it takes; the sample loop writes the chunks (:meth:`run_sample`).
        """
        self.sample_log = log
        for node in self.nodes:
            for key, out in node.outputs.items():
                out.record = log.output(key).append
            for inp in node.inputs.values():
                if not inp.local:  # (the cross-process inputs: those that can be late)
                    inp.gap_record = log.gap(f'{node.get_name()} {inp.topic.name}').append
        for entry in self.subscriptions.values():
            if entry[2] is not None:
                entry[3] = log.taken(entry[2]).append

    def log_meta(self) -> dict:
        """Return what the last chunk of the sample log says of the group's run."""
        clock = self.clock
        diagnostics = {}
        for node in self.nodes:
            try:  # the window /diagnostics would publish now: the run's last
                st = node.diagnostic_status()
                diagnostics[node.fqn] = {kv.key: kv.value for kv in st.values}
            except Exception:  # pragma: no cover - a snapshot never stops the record
                pass
        return {'members': self.member_names(), 'lockstep': self.lockstep,
                'diagnostics': diagnostics,
                'k0': None if clock is None else clock.k0,
                'k': None if clock is None else clock.k,
                'ticks': 0 if clock is None else clock.ticks,
                'skipped': 0 if clock is None else clock.skipped}

    def finish_log(self) -> None:
        """Write the sample log's last chunk (``done``): the group has run its samples."""
        if self.sample_log is not None:
            self.sample_log.finish(**self.log_meta())

    def close_log(self) -> None:
        """Write what the sample log holds that is not written yet (the process stops)."""
        if self.sample_log is not None:
            self.sample_log.close(**self.log_meta())

    def member_names(self) -> List[str]:
        """Names of the member nodes."""
        return [n.get_name() for n in self.nodes]

    @property
    def host(self):
        """Return the first member: its parameters configure the group, its clock runs it."""
        return self.nodes[0]

    @property
    def mode(self):
        """Return the time mode of the group (:mod:`ceva_ros.ros.timemode`): its host's."""
        return self.host.mode

    @property
    def lockstep(self) -> bool:
        """Return True for a lockstep group."""
        return self.host.mode.lockstep

    @property
    def k0(self) -> int:
        """Return the first sample of the group (lockstep: ``start_sample``; else when started)."""
        if self.clock is not None and self.clock.k0 is not None:
            return self.clock.k0
        return self.host.params['start_sample'] if self.lockstep else -1

    @property
    def window(self) -> int:
        """Lockstep: how far a group without cross-process inputs may lead its consumers."""
        return self.host.params['lockstep_window'] if self.nodes else 0

    def start(self):
        """
        Check that the members agree on the group parameters, build and start the sample clock.

        Raises ValueError naming the parameter and the nodes when members disagree.
        """
        if not self.nodes:
            raise ValueError('a process group needs at least one node')
        if self.clock is not None:
            return self.clock
        host = self.host
        for name in GROUP_PARAMS:
            for n in self.nodes[1:]:
                if n.params[name] != host.params[name]:
                    raise ValueError(
                        f'parameter {name}: {host.fqn} has {host.params[name]!r} but {n.fqn} '
                        f'has {n.params[name]!r}; every node of one process must agree')
        if self.lockstep and not self._cross_inputs():
            self._make_pace()
        self.dds_inputs = [i for n in self.nodes for i in n.inputs.values() if not i.local]
        self.dds_inputs += self.pace
        self._make_cable_out()
        where = host.params['sample_log_dir']
        if where and self.sample_log is None:
            import os
            from ceva_ros.ros.samplelog import SampleLog
            name = ','.join(self.member_names())
            self.keep_log(SampleLog(name, os.path.join(
                where, f'{host.get_name()}.{os.getpid()}.samples')))
        self.relink()
        self.clock = host.mode.make_clock(self)
        if self._start_at is not None:
            self.clock.set_start(self._start_at)
        self.clock.start()
        return self.clock

    def relink(self) -> None:
        """
        Hand the in-process wires over by value: each output to the inputs that can take it so.

        After every sample, a linked input gets what its producer published at that sample
        (the value its decoder would make of the message, :data:`ceva_ros.ros.signals.
        CANONICAL`) without a bus callback or a buffer; the others (an injected wire fault or
        a wire monitor, a decoder of their own) stay on the bus. Called when the group starts
        and whenever an input's wire faults change (a ``fault.*`` parameter).
        """
        outputs = {}
        for node in self.nodes:
            for out in node.outputs.values():
                if hasattr(out, 'links'):
                    outputs[out.resolved] = out
        links: dict = {}
        subs = self.bus.subscribers
        for node in self.nodes:
            takes = []
            for inp in node.inputs.values():
                out = outputs.get(inp.resolved) if inp.local else None
                cbs = subs.setdefault(inp.resolved, [])
                cb = inp._on_bus
                if out is not None and inp.linkable():
                    links.setdefault(out, []).append(inp)
                    if cb in cbs:
                        cbs.remove(cb)
                        inp.drain(node.k)
                else:
                    if inp.local and cb not in cbs:
                        cbs.append(cb)
                    takes.append(inp)
            node.takes = tuple(takes)
        for out in outputs.values():
            out.links = tuple(links.get(out, ()))
        self.links = tuple((out, tuple(inps)) for out, inps in links.items())
        self._track_links = bool(self.nodes) and getattr(self.mode, 'tracks_accepted', True)

    def _deliver_links(self, k: int) -> None:
        """After sample ``k``: every linked input takes its producer's sample ``k``."""
        for out, inputs in self.links:
            if out.sent_k != k:  # (its producer did not publish this sample)
                for inp in inputs:
                    inp.new = False
                continue
            value = out.sent_value
            if value is None:  # (no canonical value given: each decodes the message)
                for inp in inputs:
                    inp.take_linked(k, out.sent_payload)
                continue
            for inp in inputs:
                inp.value = value
                inp.sample = inp.value_sample = k
                inp.new = True
            if self._track_links:  # (real time: the time mode keeps each input's freshness)
                on_accepted = self.mode.on_accepted
                for inp in inputs:
                    on_accepted(inp)

    def _cross_inputs(self) -> list:
        return [i for n in self.nodes for i in n.inputs.values() if not i.local and i.required]

    def _make_pace(self) -> None:
        """
        Lockstep, no input from another process: pace on the consumers' outputs.

        A group that nothing outside drives (the ECU alone, say) would run to the end at once;
        it runs sample ``k`` only once each consuming block outside the group has published
        its first output of sample ``k - lockstep_window``.
        """
        from ceva_ros.ros.wires import Input
        seen = set()
        for block in self.members:
            for key in outputs_of(block):
                for consumer in WIRES[key].consumers:
                    if consumer in self.members or consumer in seen:
                        continue
                    seen.add(consumer)
                    outs = outputs_of(consumer)
                    if outs and not self.produces(outs[0]):
                        self.pace.append(Input(self.host, outs[0], lambda d: None, None))

    # -- running --------------------------------------------------------------------------------
    def run_sample(self, k: int, steady_ns: int) -> None:
        """Sample ``k``: every member's tick, then the in-process deliveries of the sample."""
        for node in self.nodes:
            node.tick(k, steady_ns)
        if self.cable_out is not None:
            self.cable_out.send(k)
        self.bus.deliver()
        if self.links:
            self._deliver_links(k)
        log = self.sample_log
        if log is not None:
            log.after_sample(k)

    def ready(self, k: int) -> bool:
        """Lockstep: every member's inputs of ``k - 1`` have arrived (and the pace allows)."""
        if not self.dds_inputs:  # in-process inputs are there after every sample
            return True
        for node in self.nodes:
            if not node.ready(k):
                return False
        lead = k - self.window
        for p in self.pace:
            if lead > self.k0 and (p.sample is None or p.sample < lead):
                return False
        return True

    def waiting_for(self) -> List[str]:
        """Lockstep: inputs (``topic from producer``) the next sample still waits for."""
        if self.clock is None:
            return []
        k = self.clock.next_k()
        if k is None:  # joining a running graph: the first message of each input
            return [f'joining: a first {i.topic.name} from {i.producer}'
                    for i in self.join_wires() if i.sample is None]
        out = []
        for node in self.nodes:
            if k == self.k0:
                break
            out += self.missing_inputs(node, k)
        return list(dict.fromkeys(out))  # an input several members share: once

    @staticmethod
    def missing_inputs(node, k: int) -> List[str]:
        """Lockstep: ``node``'s inputs (``topic from producer``) still without sample ``k - 1``."""
        return [f'{inp.topic.name} from {inp.producer}' for inp in node.inputs.values()
                if not inp.ready(k)]

    def join_wires(self) -> list:
        """
        Lockstep, joining a running graph: the wires whose stamps tell where it stands.

        The required inputs from other processes or, for a group without any, the consumers'
        outputs it paces on.
        """
        return [i for i in self.dds_inputs if i.required] or list(self.pace)

    def next_sample(self) -> Optional[int]:
        """Return the sample the group runs next (its first before it started; None: joining)."""
        if self.clock is None:
            return self.k0 if self.k0 >= 0 else None
        return self.clock.next_k()

    def poll(self) -> None:
        """
        Take every message waiting on the process's DDS subscriptions now, without the executor.

        The group polls right before a sample (and while it waits for one), so a message that
        arrived a moment before the tick is used at that tick; the executor's own event for it
        then finds nothing left to take.
        """
        self._polling = True
        try:
            for sub, handlers, _key, rec in self.subscriptions.values():
                take = sub.handle.take_message
                msg_type, raw = sub.msg_type, sub.raw
                while True:
                    got = take(msg_type, raw)
                    if got is None:
                        break
                    if rec is not None:
                        rec(got[0])
                    for h in handlers:
                        h(got[0])
        finally:
            self._polling = False

    def input_arrived(self) -> None:
        """Return a cross-process input arrived: a lockstep group may run its next sample now."""
        clock = self.clock
        if clock is not None and clock.data_driven and not self._polling:
            clock.poke()

    def set_start(self, value: float) -> None:
        """Apply a run-time change of ``start_at_s`` on any member: start (re-time) the group."""
        self._start_at = value
        if self.clock is not None:
            self.clock.set_start(value)
