"""
The node shell of a core step: inputs by wire key, the step, outputs by channel name.

A bench node (:mod:`ceva_ros.nodes`) runs the same per-sample step as the offline bench
(:mod:`ceva_ros.core.steps`): :class:`StepNode` registers one :class:`ceva_ros.ros.wires.Input`
per input wire the step declares and, each tick, hands the step what the inputs hold
(:meth:`StepNode.run_step`): the value of the sample ``k - 1``; the step's own default while no
sample of the wire was taken yet; :data:`ceva_ros.core.steps.LOST` while the input is lost (its
``<input>_lost`` fault is active: real time, nothing good for ``input_timeout_s``, or nothing
at all in the node's first seconds). The step's
outputs come back by wire key; the node writes them into its signals by channel name
(:class:`ChannelWriter`, the channels of :mod:`ceva_ros.ros.topics`) and publishes them.

What stays in the node: ROS parameters and their run-time changes, the wire encodings (event
times relative to the stamp, the ECU schedule's wire sample frame), diagnostics, event topics,
and the node's faults from what the step's monitors find.
"""

from operator import itemgetter
from typing import Any, Callable, Dict, Mapping, Optional, Sequence

from ceva_ros.core.steps import LOST
from ceva_ros.ros.base_node import CevaNode


class ChannelWriter:
    """
    Write a signal's values by channel name into a :class:`ceva_ros.ros.wires.JointOutput`.

    ``ChannelWriter(output, names)`` is compiled once from the topic's layout; calling it with
    a sequence of values in the order of ``names`` sets each channel (an array filled whole is
    set in one slice assignment).
    """

    def __init__(self, output, names: Sequence[str]):
        layout = output.layout
        channels = [layout.channel(n) for n in names]
        self.names = tuple(names)
        plan = []
        for fld in layout.fields:
            arr = getattr(output, fld)
            at = {c.index: i for i, c in enumerate(channels) if c.field == fld}
            if not at:
                continue
            if len(at) == len(arr) and len(arr) > 1:  # the whole array, in array order
                plan.append((arr, None, itemgetter(*(at[j] for j in range(len(arr))))))
            else:
                for j, i in at.items():
                    plan.append((arr, j, i))
        self._plan = tuple(plan)

    def __call__(self, values: Sequence[float]) -> None:
        """Set the channels to ``values`` (in the order of the names)."""
        for arr, j, i in self._plan:
            if j is None:
                arr[:] = i(values)
            else:
                arr[j] = values[i]


class StepNode(CevaNode):
    """
    A :class:`CevaNode` that runs one core step per tick (see the module docstring).

    A subclass builds its step, calls :meth:`add_step_inputs`, its outputs and
    :meth:`CevaNode.start`, and in ``on_tick`` calls :meth:`run_step` and publishes.
    """

    step = None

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

    def step_inputs(self) -> Dict[str, Any]:
        """Return what each input gives the step at this tick (value, its default, or LOST)."""
        values = self._step_values
        active = self.faults.active
        for key, inp, default in self._taken:
            if active and inp.fault in active:
                values[key] = LOST
            elif inp.value_sample is None:
                values[key] = default
            else:
                values[key] = inp.value
        return values

    def run_step(self, k: int, t: float):
        """Run the step on this tick's inputs; return its record (outputs: ``step_outputs``)."""
        return self.step.step(k, t, self.Ts, self.step_inputs(), self.step_outputs)
