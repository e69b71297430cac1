"""
The node shell of a core step: inputs by wire key, the step, outputs by channel name.

A bench node (:mod:`ceva_ros.nodes`) runs the same per-sample step as the offline bench
(:mod:`ceva_ros.core.steps`): :class:`StepNode` registers one :class:`ceva_ros.ros.wires.Input`
per input wire the step declares and, each tick, hands the step what the inputs hold
(:meth:`StepNode.step_inputs`): the value of the sample ``k - 1``; the step's own default while no
sample of the wire was taken yet; :data:`ceva_ros.core.steps.LOST` while the input is lost (its
``<input>_lost`` fault is active: real time, nothing good for ``input_timeout_s``, or nothing
at all in the node's first seconds). The step's
outputs come back by wire key; the node writes them into its signals by channel name
(:func:`channel_writer`, the channels of :mod:`ceva_ros.ros.topics`) and publishes them.

What stays in the node: ROS parameters and their run-time changes, the wire encodings (event
times relative to the stamp, the ECU schedule's wire sample frame), diagnostics, event topics,
and the node's faults from what the step's monitors find.
"""

from operator import itemgetter
from typing import Any, Callable, Dict, Mapping, Optional, Sequence

from ceva_ros.core.steps import LOST, make_step
from ceva_ros.ros.base_node import CevaNode

#: The fault of a node whose user's block class raised (latched: the node stays in its safe
#: state for the rest of the run; ERROR on /diagnostics, published at once).
BLOCK_RAISED = 'block_raised'


def channel_writer(output, names: Sequence[str]) -> Callable[[Sequence[float]], None]:
    """
    Return ``write(values)``: a signal's values by channel name into its ``JointOutput``.

    Compiled once from the topic's layout (:mod:`ceva_ros.ros.topics`): ``write`` takes the
    values in the order of ``names`` and sets each channel's array entry. An array whose
    channels come in array order, one after the other, is set in one slice assignment.
    """
    layout = output.layout
    channels = [layout.channel(n) for n in names]
    plan = []
    for fld in layout.fields:
        arr = getattr(output, fld)
        at = {c.index: i for i, c in enumerate(channels) if c.field == fld}
        if not at:
            continue
        first = at.get(0)
        if len(at) == len(arr) and first is not None and \
                all(at.get(j) == first + j for j in range(len(arr))):
            plan.append((arr, slice(first, first + len(arr)), None))  # in order: one slice
        elif len(at) == len(arr):
            plan.append((arr, None, itemgetter(*(at[j] for j in range(len(arr))))))
        else:
            plan.extend((arr, j, i) for j, i in at.items())
    if len(plan) == 1 and plan[0][2] is None:
        arr, part, _ = plan[0]
        if part.start == 0 and part.stop == len(names):
            def write_all(values, arr=arr):
                arr[:] = values
            return write_all
    plan = tuple(plan)

    def write(values):
        for arr, part, i in plan:
            if i is None:
                arr[:] = values[part]
            elif part is None:
                arr[:] = i(values)
            else:
                arr[part] = values[i]
    return write


class StepNode(CevaNode):
    """
    A :class:`CevaNode` that runs one core step per tick (see the module docstring).

    A subclass builds its step, calls :meth:`add_step_inputs`, its outputs and
    :meth:`CevaNode.start`, and in ``on_tick`` runs ``step.step(k, t, Ts, step_inputs(),
    step_outputs)`` and publishes.
    """

    step = None
    pluggable = True

    def block_step(self):
        """Build the node's step: the user's block class (``block_class``) or the block's own."""
        return make_step(self.block, self.params, self.Ts, self.block_class)

    def tick_safe(self, k: int) -> None:
        """Run sample ``k`` in the safe state (a user's block class raised): no block call."""
        self.k = k
        self.ticks += 1
        self._window_ticks += 1
        for inp in self.takes:
            inp.take(k)
        self.publish_safe(k)

    def on_tick_error(self, k: int, t: float, exc: Exception) -> None:
        """
        Sample ``k`` raised ``exc``: a user's block class puts the node in its safe state.

        The node then publishes its safe outputs (:meth:`publish_safe`: the timing
        controller 0 V, the valve seated) at every sample instead of calling the class again,
        and ``block_raised`` (ERROR) names the exception on /diagnostics at once. A built-in
        step's error is the ``tick`` fault as before.
        """
        if self.block_class is None:
            super().on_tick_error(k, t, exc)
            return
        self.block_failure = (f'{self.block_class.__name__} raised {type(exc).__name__}: '
                              f'{exc} at sample {k}')
        self.set_fault(BLOCK_RAISED, f'{self.block_failure}, {self.safe_state_text()}')
        self.publish_safe(k)

    def safe_state_text(self) -> str:
        """Say what the node publishes in its safe state (a shell overrides it)."""
        return 'the node holds its outputs at their last values'

    def publish_safe(self, k: int) -> None:
        """Publish sample ``k`` of the safe state: every output as it stands (shells override)."""
        for out in self.outputs.values():
            if hasattr(out, 'position'):
                out.publish(k)

    def add_step_inputs(self, step, parsers: Mapping[str, Callable], safe_state: str = '',
                        faults: Optional[Mapping[str, str]] = None,
                        safe_states: Optional[Mapping[str, str]] = None,
                        input_defaults: Optional[Mapping[str, Any]] = None) -> None:
        """
        Take each input wire of ``step`` as an :class:`ceva_ros.ros.wires.Input`.

        ``parsers``: wire key -> decoder (:mod:`ceva_ros.ros.signals`); ``safe_state`` (or per
        key ``safe_states``) says what the block does while the input is lost, ``faults``
        names the fault (default ``<key>_lost``). ``input_defaults``: what an input holds
        before its first message, per key (default the step's; the step sees its own default
        until a sample was taken either way).
        """
        self.step = step
        self.step_outputs: Dict[str, Any] = {}
        self._step_values: Dict[str, Any] = {}
        taken = []
        for key in step.inputs:
            default = (input_defaults or {}).get(key, step.defaults[key])
            inp = self.add_input(key, parsers[key], default,
                                 safe_state=(safe_states or {}).get(key, safe_state),
                                 fault=(faults or {}).get(key))
            taken.append((key, inp, step.defaults[key]))
            self._step_values[key] = step.defaults[key]
        self._taken = tuple(taken)
        self._pairs = tuple((key, inp) for key, inp, _ in taken)
        self._all_taken = False

    def step_inputs(self) -> Dict[str, Any]:
        """Return what each input gives the step at this tick (value, its default, or LOST)."""
        values = self._step_values
        active = self.faults.active
        if active:
            for key, inp, default in self._taken:
                if inp.fault in active or inp.mixed_until is not None:  # (lost, two writers)
                    values[key] = LOST
                else:
                    values[key] = default if inp.value_sample is None else inp.value
        elif self._all_taken:
            for key, inp in self._pairs:
                values[key] = inp.value
        else:  # (before every input's first sample: the step's default on those without)
            every = True
            for key, inp, default in self._taken:
                if inp.value_sample is None:
                    values[key] = default
                    every = False
                else:
                    values[key] = inp.value
            self._all_taken = every
        return values
