"""
Messages to plain data: dicts, YAML as ``ros2 topic echo`` prints it, flattened CSV columns.

``rosidl_runtime_py`` is not installable here, so this is its ``message_to_ordereddict`` /
``message_to_yaml`` / ``message_to_csv`` done again from ``get_fields_and_field_types()``
(rclpy messages) and from the dataclass fields of ``rosbags`` messages (bags read offline).
"""

import array
import dataclasses
import re

import yaml

try:  # numpy arrays come from rosbags' deserializer and from rclpy numeric fields
    import numpy as _np
except ImportError:  # pragma: no cover
    _np = None


def _is_message(value):
    return hasattr(value, 'get_fields_and_field_types') or (
        dataclasses.is_dataclass(value) and hasattr(value, '__msgtype__'))


def _fields(msg):
    if hasattr(msg, 'get_fields_and_field_types'):
        return list(msg.get_fields_and_field_types())
    return [f.name for f in dataclasses.fields(msg) if not f.name.startswith('__')]


def to_plain(value):
    """Convert a message field value to plain Python data (dicts, lists, scalars)."""
    if _is_message(value):
        return msg_to_dict(value)
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, array.array):
        return value.tolist()
    if _np is not None and isinstance(value, _np.ndarray):
        return value.tolist()
    if _np is not None and isinstance(value, _np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    return value


def msg_to_dict(msg):
    """Return the message as a dict of its fields in definition order (nested as dicts)."""
    return {name: to_plain(getattr(msg, name)) for name in _fields(msg)}


def _split_path(path):
    return [p for p in re.split(r'[.\[\]]+', path) if p]


def get_field(data, path):
    """
    Return the part of ``data`` (a ``msg_to_dict`` result) at ``path``.

    ``path`` is dotted as in ``ros2 topic echo --field header.stamp``; sequence elements are
    reached by index (``position.0`` or ``position[0]``). ``KeyError`` names a missing part.
    """
    value = data
    for part in _split_path(path):
        if isinstance(value, dict):
            if part not in value:
                raise KeyError(f'no field {part!r} in {path!r} (fields: {", ".join(value)})')
            value = value[part]
        elif isinstance(value, list):
            try:
                value = value[int(part)]
            except (ValueError, IndexError):
                raise KeyError(f'bad index {part!r} in {path!r} (length {len(value)})') from None
        else:
            raise KeyError(f'{path!r}: {part!r} is below a scalar')
    return value


class _EchoDumper(yaml.SafeDumper):
    """YAML emitter of ``ros2 topic echo`` (block style, fields in definition order)."""


def to_yaml(data):
    """Render plain data as ``ros2 topic echo`` prints one message (without the ``---``)."""
    if not isinstance(data, (dict, list)):
        return yaml.dump(data, Dumper=_EchoDumper, default_flow_style=False,
                         allow_unicode=True).replace('\n...\n', '\n')
    return yaml.dump(data, Dumper=_EchoDumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=1 << 16)


def flatten(data, prefix=''):
    """
    Flatten plain data to ``[(column, scalar), ...]``.

    Nested fields join with ``.`` and sequence elements take ``[i]``:
    ``header.stamp.sec``, ``name[0]``, ``position[0]``.
    """
    out = []
    if isinstance(data, dict):
        for key, value in data.items():
            out.extend(flatten(value, f'{prefix}.{key}' if prefix else key))
    elif isinstance(data, list):
        for i, value in enumerate(data):
            out.extend(flatten(value, f'{prefix}[{i}]'))
    else:
        out.append((prefix or 'data', data))
    return out


def csv_cell(value):
    """Format one scalar for CSV as ``ros2 topic echo --csv`` does (``True`` / ``False``)."""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def select_joints(data, valve):
    """
    Keep one valve of an engine signal: the joints named ``valve`` or ``valve/...``.

    ``data`` is a ``sensor_msgs/JointState`` as :func:`msg_to_dict` gives it; the result has
    the same fields, with ``name`` and each non-empty ``position`` / ``velocity`` / ``effort``
    reduced to that valve's joints. ``KeyError`` says why nothing can be selected (not a
    JointState, or no such joint, naming the joints there are).
    """
    names = data.get('name') if isinstance(data, dict) else None
    if not isinstance(names, list):
        raise KeyError('not a sensor_msgs/JointState (no joint names to select from)')
    keep = [i for i, n in enumerate(names) if n == valve or n.startswith(valve + '/')]
    if not keep:
        shown = [n for n in names if '/' not in n]
        raise KeyError(f'no joint {valve!r} (joints: {", ".join(shown) or "none"})')
    out = dict(data)
    out['name'] = [names[i] for i in keep]
    for fld in ('position', 'velocity', 'effort'):
        values = data.get(fld)
        if isinstance(values, list) and len(values) == len(names):
            out[fld] = [values[i] for i in keep]
    return out
