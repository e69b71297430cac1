"""
A user's block class, loaded by name: the step that takes a bench block's place.

A **block class** is a :class:`ceva_ros.core.steps.BlockStep` subclass (plain Python, no ROS):
it says which block it stands for (``block = 'timing_controller'``), the wires it takes and
gives, their defaults, its parameters (``PARAMS``: a tuple of
:class:`ceva_ros.core.paramspec.ParamSpec`, declared by the node that runs it) and
``step(k, t, period, inputs, outputs)``. The same class runs in the offline loop
(``Bench(scenario, steps={block: cls})``), in any process group (the node shell of its block
builds it instead of the built-in step: the ``block_class`` parameter) and from the command
line (``ceva-bench run --node BLOCK=SPEC``), the way ros2_control loads a controller into the
process that owns the real-time loop.

A **spec** names the class in one of three ways:

* ``path/to/file.py:Class`` (a file; relative to the working directory),
* ``package.module:Class`` (an importable module),
* ``name``: an entry point of the ``ceva_ros.blocks`` group (``setup.py``:
  ``entry_points={'ceva_ros.blocks': ['my_pi = my_pkg.pi:PiController']}``).

Every way a spec can be wrong raises :class:`PluginError` (a ValueError) with one line that
names the spec and what is wrong: no such file or module, no such class, an import that
raises, a class that is not a block step of that node's block.
"""

import importlib
import importlib.metadata
import importlib.util
import os
import sys
from typing import Dict, Tuple

from ceva_ros.core.paramspec import ParamSpec
from ceva_ros.core.steps import BlockStep, check_step, STEP_TYPES

#: The entry-point group of installed block classes.
ENTRY_POINT_GROUP = 'ceva_ros.blocks'

_loaded: Dict[Tuple[str, str], type] = {}


class PluginError(ValueError):
    """A block class that cannot be used; the message is one line naming the spec."""


def _module_from_file(path: str, spec: str):
    if not os.path.isfile(path):
        raise PluginError(f'{spec}: no file {path}')
    name = '_ceva_block_' + os.path.splitext(os.path.basename(path))[0].replace('-', '_')
    mspec = importlib.util.spec_from_file_location(name, os.path.abspath(path))
    if mspec is None or mspec.loader is None:
        raise PluginError(f'{spec}: {path} is not a Python file')
    module = importlib.util.module_from_spec(mspec)
    sys.modules[name] = module
    try:
        mspec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[name]
        raise PluginError(f'{spec}: importing {path} raised {type(exc).__name__}: {exc}') \
            from None
    return module


def _module(name: str, spec: str):
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name and (name == exc.name or name.startswith(exc.name + '.')):
            raise PluginError(f'{spec}: no module {exc.name}') from None
        raise PluginError(f'{spec}: importing {name} raised ModuleNotFoundError: {exc}') \
            from None
    except Exception as exc:
        raise PluginError(f'{spec}: importing {name} raised {type(exc).__name__}: {exc}') \
            from None


def _entry_point(name: str, spec: str) -> type:
    found = [ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
             if ep.name == name]
    if not found:
        names = sorted(ep.name for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP))
        known = f'installed: {", ".join(names)}' if names else 'none is installed'
        raise PluginError(f'{spec}: no file:Class or module:Class, and no entry point {name!r} '
                          f'in {ENTRY_POINT_GROUP} ({known})')
    try:
        return found[0].load()
    except Exception as exc:
        raise PluginError(f'{spec}: loading entry point {found[0].value} raised '
                          f'{type(exc).__name__}: {exc}') from None


def resolve(spec: str) -> type:
    """Return the class that ``spec`` names (not yet checked as a block of any kind)."""
    spec = spec.strip()
    if not spec:
        raise PluginError('an empty block class spec (give file.py:Class, module:Class or an '
                          f'entry point of {ENTRY_POINT_GROUP})')
    if ':' not in spec:
        return _entry_point(spec, spec)
    where, _, cls_name = spec.rpartition(':')
    if not cls_name.isidentifier():
        raise PluginError(f'{spec}: {cls_name!r} is not a class name')
    if where.endswith('.py') or os.sep in where:
        module = _module_from_file(where, spec)
    else:
        module = _module(where, spec)
    try:
        return getattr(module, cls_name)
    except AttributeError:
        raise PluginError(f'{spec}: no class {cls_name} in {where}') from None


def check_block_class(cls, block: str, spec: str = '') -> type:
    """Return ``cls`` if it is a block step of ``block``; raise :class:`PluginError` if not."""
    label = spec or getattr(cls, '__name__', repr(cls))
    if not isinstance(cls, type) or not issubclass(cls, BlockStep):
        raise PluginError(f'{label}: not a block step (a subclass of '
                          'ceva_ros.core.steps.BlockStep with block, inputs, outputs, defaults '
                          'and step())')
    if cls.block != block:
        stands = repr(cls.block) if cls.block else 'no block'
        raise PluginError(f'{label}: stands for {stands}, not {block} (set block = {block!r})')
    if cls.step is BlockStep.step:
        raise PluginError(f'{label}: has no step(k, t, period, inputs, outputs)')
    try:
        check_step(cls)
    except ValueError as exc:
        raise PluginError(f'{label}: {exc}') from None
    missing = sorted(set(STEP_TYPES[block].outputs) - set(cls.outputs))
    if missing:
        raise PluginError(f'{label}: gives no {", ".join(missing)} (every output of {block} '
                          'is needed by the bench)')
    specs = getattr(cls, 'PARAMS', ())
    if not isinstance(specs, (tuple, list)) or \
            not all(isinstance(s, ParamSpec) for s in specs):
        raise PluginError(f'{label}: PARAMS must be a tuple of ceva_ros.core.paramspec.ParamSpec')
    return cls


def load_block_class(spec: str, block: str) -> type:
    """Return the block class ``spec`` names, checked as a step of ``block`` (cached)."""
    key = (spec.strip(), block)
    cls = _loaded.get(key)
    if cls is None:
        if block not in STEP_TYPES:
            raise PluginError(f'{spec}: {block!r} is not a bench block; one of '
                              f'{", ".join(STEP_TYPES)}')
        cls = check_block_class(resolve(spec), block, spec.strip())
        _loaded[key] = cls
    return cls


def block_param_specs(cls) -> Tuple[ParamSpec, ...]:
    """Return the parameters a block class declares (its ``PARAMS``)."""
    return tuple(getattr(cls, 'PARAMS', ()))
