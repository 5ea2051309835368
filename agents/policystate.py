"""What playing changes, as plain data for a run's checkpoint: a batch policy's state, and arrays as tensors.

A run's opponent is built anew from its name or file when the run resumes (agents/opponents.py;
``[run] opponent_sha256`` makes sure that it is the same network), so its checkpoint keeps only
what playing changes: its generators (numpy's and torch's) and its numpy arrays (per-arena state,
such as a bouncing partner's target speeds or the member a mixture drew for each arena), and
those of the policies it holds (a mixture's members, a partner mix's groups). :func:`policy_state`
finds them among the policy's attributes, as nn.Module finds its parameters, and
:func:`load_policy_state` sets them in a policy built the same way. Networks (fixed while a run
trains) and plain settings (numbers, strings, configs, set when the policy is built) are left
out. The state holds tensors, numbers, strings, lists and dicts only (:func:`tensors`: numpy
arrays become tensors; :func:`arrays` turns them back), so no checkpoint keeps a pickled object.
"""

from __future__ import annotations

import types
from typing import Any

import numpy as np
import torch
from torch import nn


def tensors(tree: Any) -> Any:
    """``tree`` (dicts, lists, values) with each numpy array as a tensor of its dtype and bits (a copy)."""
    if isinstance(tree, np.ndarray):
        return torch.from_numpy(tree.copy())
    if isinstance(tree, dict):
        return {key: tensors(value) for key, value in tree.items()}
    if isinstance(tree, list):
        return [tensors(value) for value in tree]
    return tree


def arrays(tree: Any) -> Any:
    """The inverse of :func:`tensors`: each tensor of ``tree`` as a numpy array (a copy)."""
    if isinstance(tree, torch.Tensor):
        return tree.numpy().copy()
    if isinstance(tree, dict):
        return {key: arrays(value) for key, value in tree.items()}
    if isinstance(tree, list):
        return [arrays(value) for value in tree]
    return tree


def _holds_policies(value: Any) -> bool:
    """Whether ``value`` is a policy object (a callable instance with attributes), not a network or function."""
    return (callable(value) and hasattr(value, "__dict__")
            and not isinstance(value, type | nn.Module | types.FunctionType | types.MethodType))


def _kept(value: Any) -> bool:
    """Whether playing may change ``value``: a generator, an array (None where it is made on the first
    reset), a policy, or a list of any of them."""
    if value is None or isinstance(value, np.random.Generator | torch.Generator | np.ndarray):
        return True
    if isinstance(value, list | tuple):
        return any(_kept(item) for item in value)
    return _holds_policies(value)


def _state(value: Any) -> Any:
    if isinstance(value, np.random.Generator):
        return value.bit_generator.state
    if isinstance(value, torch.Generator):
        return value.get_state()
    if value is None or isinstance(value, np.ndarray):
        return tensors(value)
    if isinstance(value, list | tuple):
        return [_state(item) if _kept(item) else None for item in value]
    return policy_state(value)


def _kept_attributes(policy: object) -> dict[str, Any]:
    """The attributes of ``policy`` that its state keeps, by name, in sorted order."""
    return {name: value for name, value in sorted(vars(policy).items()) if _kept(value)}


def policy_state(policy: object) -> dict[str, Any]:
    """What playing has changed in ``policy`` (the module docstring), by attribute name, as plain data."""
    return {name: _state(value) for name, value in _kept_attributes(policy).items()}


def _load(value: Any, state: Any, where: str) -> Any:
    """``value`` (an attribute of a policy built anew) set from ``state``; returns what the attribute holds then."""
    if isinstance(value, np.random.Generator):
        value.bit_generator.state = state
        return value
    if isinstance(value, torch.Generator):
        value.set_state(state)
        return value
    if value is None or isinstance(value, np.ndarray):
        if state is not None and not isinstance(state, torch.Tensor):
            raise ValueError(f"{where}: an array's state is a tensor or None, not {type(state).__name__}")
        return arrays(state)
    if isinstance(value, list | tuple):
        if not isinstance(state, list) or len(state) != len(value):
            raise ValueError(f"{where}: the state of {len(value)} items is not a list of as many")
        items = [_load(item, saved, f"{where}[{i}]") if _kept(item) else item
                 for i, (item, saved) in enumerate(zip(value, state))]
        return type(value)(items)
    load_policy_state(value, state, where)
    return value


def load_policy_state(policy: object, state: Any, where: str = "opponent") -> None:
    """Set ``policy``, built as the one :func:`policy_state` read, to that state; ValueError for the state
    of another kind of policy."""
    kept = _kept_attributes(policy)
    if not isinstance(state, dict) or sorted(state) != list(kept):
        found = sorted(state) if isinstance(state, dict) else type(state).__name__
        raise ValueError(f"{where}: the state of a policy with {found}, not this {type(policy).__name__}'s "
                         f"{list(kept)}")
    for name, value in kept.items():
        setattr(policy, name, _load(value, state[name], f"{where}.{name}"))
