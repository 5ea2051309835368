"""How the world's numbers are held, for :mod:`duel2d.world`'s formulas, which are written once for both: a
``World``'s float64 arrays (one entry per arena or agent) with numpy's functions (:data:`NUMPY`), a
``SingleWorld``'s Python floats with the math module's (:data:`SCALAR`); :class:`Backend` is the ``xp`` that
a formula takes."""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, cast, overload

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]  # the world's state and formulas are float64 (observations float32)
BoolArray = npt.NDArray[np.bool_]
# A number of the world: a float in a SingleWorld, an array with one entry per arena (or agent) in a World;
# a flag is a comparison of numbers, and a signed result a flag's +1 / 0 (`Backend.signed`) less another's.
# The arrays are float64; numpy's stubs type some float64 results (a float plus a bool array) as floating.
Number = float | npt.NDArray[np.floating]
Flag = bool | BoolArray
Signed = int | npt.NDArray[np.int8]
Pair = Sequence[Number]  # (x, y): a tuple, an array's two components, or a SingleWorld's [x, y] list
# World.sight's (cos theta_a, cos theta_b, distance, line of sight, can_fire_a, can_fire_b); a World's
# (and a TeamWorld's) holds arrays.
Sight = tuple[Number, Number, Number, Flag, Flag, Flag]
ArraySight = tuple[npt.NDArray[np.floating], npt.NDArray[np.floating], npt.NDArray[np.floating],
                   BoolArray, BoolArray, BoolArray]
# Own-frame actions or world-frame (x, y) pairs laid out as World.positions: an array in a World,
# (seat a's, seat b's) pairs in a SingleWorld.
Vectors = FloatArray | Sequence[Sequence[float]]


def _clip(x: float, low: float, high: float) -> float:
    return low if x < low else (high if x > high else x)


def _where(condition: bool, x: Pair | Number, y: Pair | Number) -> Pair | Number:
    return x if condition else y


def _clip_array(x: FloatArray, low: float, high: float) -> FloatArray:
    return np.minimum(np.maximum(x, low), high)  # np.clip's values, without its Python-level dispatch


def _signed_array(flag: BoolArray) -> npt.NDArray[np.int8]:
    return flag.astype(np.int8)


class Where(Protocol):
    """``where(condition, x, y)``: x where the condition holds, else y. On pairs numpy's returns the two
    selected components stacked in one array, which unpacks as the pair does."""

    @overload
    def __call__(self, condition: Flag, x: Pair, y: Pair, /) -> Pair | FloatArray: ...
    @overload
    def __call__(self, condition: Flag, x: Number, y: Number, /) -> Number: ...


@dataclass(frozen=True)
class Backend:
    """The functions of the formulas that depend on how the numbers are held (the module docstring's
    ``xp``): numpy's, on arrays, for a World (:data:`NUMPY`); the math module's and Python's, on floats,
    for a SingleWorld (:data:`SCALAR`). Each takes the numbers of its own world only: the types say
    what either does, ``Number`` in and ``Number`` out, so the formulas are typed once for both."""

    hypot: Callable[[Number, Number], Number]
    exp: Callable[[Number], Number]
    cos: Callable[[Number], Number]
    radians: Callable[[Number], Number]
    clip: Callable[[Number, float, float], Number]
    where: Where
    maximum: Callable[[Number, Number], Number]
    logical_not: Callable[[Flag], Flag]
    signed: Callable[[Flag], Signed]


# A backend's functions take its own world's numbers (float64 arrays, or floats and bools), not the other's:
# the casts say that they serve as Backend's wider signatures (which np.where's ArrayLike, not taking a
# tuple of unions, and the scalar functions' floats do not spell). cast returns its argument unchanged.
NUMPY = Backend(hypot=np.hypot, exp=np.exp, cos=np.cos, radians=np.radians,
                clip=cast("Callable[[Number, float, float], Number]", _clip_array),
                where=cast("Where", np.where),
                maximum=np.maximum, logical_not=np.logical_not, signed=cast("Callable[[Flag], Signed]", _signed_array))
SCALAR = Backend(hypot=math.hypot, exp=math.exp, cos=math.cos, radians=math.radians,
                 clip=cast("Callable[[Number, float, float], Number]", _clip),
                 where=cast("Where", _where),
                 maximum=cast("Callable[[Number, Number], Number]", max), logical_not=operator.not_,
                 signed=cast("Callable[[Flag], Signed]", int))
