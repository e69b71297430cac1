"""
Parameter specifications: declared once, with type, SI unit, range and description.

A :class:`ParamSpec` is the single source of a parameter's metadata. The pure core validates its
configuration with it (``ValueError`` naming the parameter, the value and the allowed range) and
the ROS nodes turn the same specs into ``rcl_interfaces/ParameterDescriptor``s
(``ceva_ros.ros.params``), in the style of ros2_controllers' generate_parameter_library YAML.
"""

from dataclasses import dataclass, fields
import math
from typing import Any, ClassVar, Dict, Iterable, Optional, Tuple


@dataclass(frozen=True)
class ParamSpec:
    """
    One parameter: name, default, SI unit, description and allowed range.

    ``low``/``high`` are inclusive unless ``low_exclusive``/``high_exclusive`` is set (a mass must
    be > 0, not >= 0). ``choices`` restricts a string parameter. ``read_only`` marks structural
    parameters (sample time, topic layout) that cannot change while a node runs.
    """

    name: str
    default: Any
    unit: str
    description: str
    low: Optional[float] = None
    high: Optional[float] = None
    low_exclusive: bool = False
    high_exclusive: bool = False
    choices: Optional[Tuple[str, ...]] = None
    read_only: bool = False

    @property
    def kind(self) -> type:
        """Python type of the parameter (bool, int, float, str or list)."""
        if isinstance(self.default, bool):
            return bool
        if isinstance(self.default, int):
            return int
        if isinstance(self.default, float):
            return float
        if isinstance(self.default, str):
            return str
        if isinstance(self.default, (list, tuple)):
            return list
        raise TypeError(f'parameter {self.name}: unsupported default {self.default!r}')

    def range_text(self) -> str:
        """Human-readable allowed range, e.g. ``(0, inf) kg``."""
        if self.choices is not None:
            return 'one of ' + ', '.join(self.choices)
        lo = '-inf' if self.low is None else f'{self.low:g}'
        hi = 'inf' if self.high is None else f'{self.high:g}'
        left = '(' if (self.low is None or self.low_exclusive) else '['
        right = ')' if (self.high is None or self.high_exclusive) else ']'
        unit = f' {self.unit}' if self.unit and self.unit != '1' else ''
        return f'{left}{lo}, {hi}{right}{unit}'

    def check(self, value: Any) -> Any:
        """
        Return ``value`` converted to the parameter's type, or raise ``ValueError``.

        The message names the parameter, the value and the allowed range.
        """
        kind = self.kind
        if kind is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            value = float(value)
        elif kind is int and isinstance(value, float) and value.is_integer():
            value = int(value)
        if kind is list:
            if not isinstance(value, (list, tuple)):
                raise ValueError(f'parameter {self.name}={value!r}: expected a list')
            items = [float(v) for v in value]
            for v in items:
                if not math.isfinite(v):
                    raise ValueError(f'parameter {self.name}={value!r}: non-finite element')
                self._check_range(v, value)
            return items
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            raise ValueError(
                f'parameter {self.name}={value!r}: expected {kind.__name__}, '
                f'allowed {self.range_text()}')
        if kind is str:
            if self.choices is not None and value not in self.choices:
                raise ValueError(
                    f'parameter {self.name}={value!r} not allowed: {self.range_text()}')
            return value
        if kind in (int, float):
            if isinstance(value, float) and math.isnan(value):
                raise ValueError(
                    f'parameter {self.name}=nan not allowed: {self.range_text()}')
            self._check_range(value, value)
        return value

    def _check_range(self, v: float, shown: Any) -> None:
        bad = False
        if self.low is not None:
            bad |= v <= self.low if self.low_exclusive else v < self.low
        if self.high is not None:
            bad |= v >= self.high if self.high_exclusive else v > self.high
        if kind_is_infinite(v) and (self.low is None or self.high is None):
            bad = True
        if bad:
            raise ValueError(
                f'parameter {self.name}={shown!r} out of range: allowed {self.range_text()}')


def kind_is_infinite(v: float) -> bool:
    """Return True for +/-inf (never a valid physical parameter)."""
    return isinstance(v, float) and math.isinf(v)


def spec_table(specs: Iterable[ParamSpec]) -> Dict[str, ParamSpec]:
    """Index specs by name, refusing duplicates."""
    table: Dict[str, ParamSpec] = {}
    for s in specs:
        if s.name in table:
            raise ValueError(f'parameter {s.name} declared twice')
        table[s.name] = s
    return table


def validate(specs: Dict[str, ParamSpec], values: Dict[str, Any]) -> Dict[str, Any]:
    """
    Merge ``values`` over the defaults of ``specs`` and check every one.

    Unknown names raise ``ValueError`` too, so a typo in a YAML file is not silently ignored.
    """
    unknown = set(values) - set(specs)
    if unknown:
        raise ValueError(f'unknown parameter(s): {", ".join(sorted(unknown))}')
    out = {}
    for name, spec in specs.items():
        out[name] = spec.check(values.get(name, spec.default))
    return out


class SpecConfig:
    """
    Base of the cores' frozen dataclass configurations: every field declared by a ParamSpec.

    A subclass sets ``SPECS`` (its spec table) and calls ``self.check_fields()`` first in its
    ``__post_init__`` (then checks the relations between fields); ``from_dict`` builds one from
    a mapping and refuses unknown names.
    """

    SPECS: ClassVar[Dict[str, ParamSpec]] = {}

    def check_fields(self) -> None:
        """Validate every field with its ParamSpec (lists become tuples: the config is frozen)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        for name, value in validate(self.SPECS, values).items():
            object.__setattr__(self, name, tuple(value) if isinstance(value, list) else value)

    @classmethod
    def from_dict(cls, values: dict):
        """Build from a mapping (unknown names raise ValueError)."""
        validate(cls.SPECS, dict(values))
        return cls(**values)
