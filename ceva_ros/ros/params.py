"""
ROS parameters from :class:`ceva_ros.core.paramspec.ParamSpec`: declared once, checked always.

``descriptor(spec)`` builds the ``rcl_interfaces/ParameterDescriptor`` (type, description with
the SI unit and range, ``FloatingPointRange`` / ``IntegerRange``, ``read_only``);
:class:`SpecParameters` declares a node's specs, refuses an out-of-range value at start-up with a
``ValueError`` naming the parameter and its range, and refuses one at run time through
``add_on_set_parameters_callback`` (the SetParameters service answers with the same message).
A run-time change of a parameter the node does not declare is refused with
:class:`UndeclaredParameters`, naming the node and the parameters (rclpy's own refusal names
none of them).
"""

from typing import Any, Callable, Dict, Iterable, Optional, Set

from ceva_ros.core.paramspec import ParamSpec, spec_table
from rcl_interfaces.msg import (
    FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult)
from rclpy.exceptions import (
    InvalidParameterTypeException, InvalidParameterValueException, ParameterNotDeclaredException)

_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
    list: ParameterType.PARAMETER_DOUBLE_ARRAY,
}


class UndeclaredParameters(ParameterNotDeclaredException):
    """
    A change of parameters that a node does not declare, refused naming the node and them.

    A ``ParameterNotDeclaredException`` (what ``set_parameters`` raises and the SetParameters
    service answers with as its reason), whose text is
    ``/ns/node: parameter nope is not declared by this node``.
    """

    def __init__(self, node_name: str, names: Iterable[str]):
        self.node_name = node_name
        self.names = list(names)
        one = len(self.names) == 1
        Exception.__init__(
            self, f'{node_name}: parameter{"" if one else "s"} {", ".join(self.names)} '
            f'{"is" if one else "are"} not declared by this node')


def range_text(spec: ParamSpec) -> str:
    """Return the allowed values of a spec as text (``ParamSpec.range_text`` for numbers)."""
    if spec.kind is bool:
        return 'true or false'
    if spec.kind is str and spec.choices is None:
        return 'any text'
    return spec.range_text()


def descriptor(spec: ParamSpec, read_only: Optional[bool] = None) -> ParameterDescriptor:
    """
    Return the ParameterDescriptor of one spec.

    The description carries the SI unit and the allowed range (``ParamSpec.range_text``); a
    numeric range with both bounds becomes a ``FloatingPointRange`` / ``IntegerRange`` (inclusive;
    an exclusive bound is enforced by :class:`SpecParameters`' callback and noted in
    ``additional_constraints``). ``read_only`` overrides ``spec.read_only`` when given.
    """
    kind = spec.kind
    unit = spec.unit if spec.unit else '1'
    d = ParameterDescriptor(
        name=spec.name,
        type=_TYPES[kind],
        description=f'{spec.description} [{unit}]; allowed {range_text(spec)}',
        additional_constraints=f'allowed {range_text(spec)}',
        read_only=spec.read_only if read_only is None else read_only,
        dynamic_typing=False,
    )
    if kind in (float, list) and (spec.low is not None or spec.high is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=-float('inf') if spec.low is None else float(spec.low),
            to_value=float('inf') if spec.high is None else float(spec.high), step=0.0)]
    elif kind is int and spec.low is not None and spec.high is not None:
        lo = int(spec.low) + (1 if spec.low_exclusive else 0)
        hi = int(spec.high) - (1 if spec.high_exclusive else 0)
        d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    return d


def _ros_value(spec: ParamSpec, value: Any) -> Any:
    """Convert a spec default to what rclpy expects for the declared type."""
    if spec.kind is list:
        return [float(v) for v in value]
    if spec.kind is float:
        return float(value)
    return value


class SpecParameters:
    """
    Declares ParamSpecs on a node and keeps the checked values.

    ``values`` holds the current value of every declared parameter (as ``ParamSpec.check``
    returns it). ``on_change(name, value)`` is called after a run-time change was accepted.
    ``settable`` names the parameters that may change at run time; every other one is declared
    read-only (a node that cannot apply a change says so instead of ignoring it).
    """

    def __init__(self, node, specs: Iterable[ParamSpec], settable: Iterable[str] = (),
                 on_change: Optional[Callable[[str, Any], None]] = None,
                 check: Optional[Callable[[str, Any], None]] = None):
        self.node = node
        self.specs: Dict[str, ParamSpec] = spec_table(specs)
        self.settable: Set[str] = set(settable)
        self.on_change = on_change
        self.check = check
        self.values: Dict[str, Any] = {}
        #: Once set (the node runs), ``use_sim_time`` cannot change any more.
        self.running = False
        self._declaring = True
        self._coerce_overrides()
        if hasattr(node, 'add_pre_set_parameters_callback'):
            node.add_pre_set_parameters_callback(self._coerce_callback)
        node.add_on_set_parameters_callback(self._check_callback)
        for spec in self.specs.values():
            self._declare(spec)
        self._declaring = False
        if hasattr(node, 'add_post_set_parameters_callback'):
            node.add_post_set_parameters_callback(self._post_callback)

    def _declare(self, spec: ParamSpec) -> None:
        read_only = spec.read_only or spec.name not in self.settable
        try:
            param = self.node.declare_parameter(
                spec.name, _ros_value(spec, spec.default), descriptor(spec, read_only))
        except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
            override = getattr(self.node, '_parameter_overrides', {}).get(spec.name)
            shown = override.value if override is not None else '?'
            raise ValueError(
                f'{self.node.get_fully_qualified_name()}: parameter {spec.name}={shown!r} '
                f'refused: allowed {spec.range_text()} ({exc})') from None
        self.values[spec.name] = spec.check(_plain(param.value))

    def _float_spec(self, name: str) -> Optional[ParamSpec]:
        spec = self.specs.get(name)
        return spec if spec is not None and spec.kind in (float, list) else None

    def _coerce(self, p):
        """Turn an integer (array) given for a floating point parameter into a float (array)."""
        from rclpy.parameter import Parameter
        if self._float_spec(p.name) is None:
            return p
        if p.type_ == Parameter.Type.INTEGER:
            return Parameter(p.name, value=float(p.value))
        if p.type_ == Parameter.Type.INTEGER_ARRAY:
            return Parameter(p.name, value=[float(v) for v in p.value])
        return p

    def _coerce_overrides(self) -> None:
        overrides = getattr(self.node, '_parameter_overrides', None)
        if overrides:
            for name in list(overrides):
                if self._float_spec(name) is not None:
                    overrides[name] = self._coerce(overrides[name])

    def _coerce_callback(self, parameters):
        """Before a change: refuse undeclared names (naming them), coerce integers to floats."""
        unknown = [p.name for p in parameters if not self.node.has_parameter(p.name)]
        if unknown and not getattr(self.node, '_allow_undeclared_parameters', False):
            raise UndeclaredParameters(self.node.get_fully_qualified_name(), unknown)
        return [self._coerce(p) for p in parameters]

    def _check_callback(self, parameters) -> SetParametersResult:
        for p in parameters:
            if p.name == 'use_sim_time' and self.running:
                return SetParametersResult(
                    successful=False, reason='parameter use_sim_time cannot change under a '
                    'running graph (lockstep sets it at start-up)')
            spec = self.specs.get(p.name)
            if spec is None:
                continue
            try:
                value = spec.check(_plain(p.value))
                if self.check is not None and not self._declaring:
                    self.check(p.name, value)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _post_callback(self, parameters) -> None:
        if self._declaring:
            return
        for p in parameters:
            spec = self.specs.get(p.name)
            if spec is None:
                continue
            value = spec.check(_plain(p.value))
            self.values[p.name] = value
            if self.on_change is not None:
                self.on_change(p.name, value)


def _plain(value: Any) -> Any:
    """Turn rclpy array values (array.array) into lists for ParamSpec.check."""
    if hasattr(value, 'tolist') and not isinstance(value, (str, bytes)):
        return value.tolist()
    return value


def prefixed(specs: Iterable[ParamSpec], prefix: str = '',
             exclude: Iterable[str] = ()) -> list:
    """Return copies of ``specs`` named ``prefix + name`` (``laser.x``), minus ``exclude``."""
    from dataclasses import replace
    skip = set(exclude)
    return [replace(s, name=prefix + s.name) for s in specs if s.name not in skip]


def params_yaml(node_doc: str, specs: Iterable[ParamSpec]) -> str:
    """
    Return a ``--params-file`` YAML of ``specs`` at their defaults, one comment per parameter.

    Keyed ``/**:`` so that it still applies after ``-r __node:=...`` or ``-r __ns:=...``.
    Dotted names (``laser.noise_std_m``) become nested maps, as rcl's parser expects.
    """
    lines = [f'# {node_doc}', '# Generated from the ParamSpecs (ceva_ros.ros.params.params_yaml).',
             '/**:', '  ros__parameters:']
    lines += parameter_lines(
        (s.name, yaml_value(_ros_value(s, s.default)),
         f'{s.description} [{s.unit}], {range_text(s)}{", read-only" if s.read_only else ""}')
        for s in specs)
    return '\n'.join(lines) + '\n'


def parameter_lines(entries, indent: str = '    ') -> list:
    """
    Return the YAML lines of ``ros__parameters`` entries ``(dotted name, value text, comment)``.

    Dotted names (``laser.noise_std_m``) become one nested map per prefix, as rcl's parser
    expects; a comment (None: none) goes on the line above its value.
    """
    groups: Dict[str, list] = {}
    for name, text, comment in entries:
        head, _, tail = name.rpartition('.')
        groups.setdefault(head, []).append((tail, text, comment))
    lines = []
    for head, items in groups.items():
        inner = indent
        if head:
            lines.append(f'{indent}{head}:')
            inner = indent + '  '
        for name, text, comment in items:
            if comment is not None:
                lines.append(f'{inner}# {comment}')
            lines.append(f'{inner}{name}: {text}')
    return lines


def _yaml_float(x: float) -> str:
    text = repr(float(x))
    mantissa, e, exp = text.partition('e')
    if e and '.' not in mantissa:
        text = f'{mantissa}.0e{exp}'  # YAML 1.1 reads 1e-06 as a string
    return text


def yaml_value(v: Any) -> str:
    """Return a parameter value as YAML text that rcl's parser reads back with its type."""
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return _yaml_float(v)
    if isinstance(v, list):
        return '[' + ', '.join(_yaml_float(x) for x in v) + ']'
    if isinstance(v, str):
        return f"'{v}'"
    return str(v)
