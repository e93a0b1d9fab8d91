"""Paper lane numbers and SUMO lane indices, converted in one place.

The paper numbers the lanes from the outer edge: lane 1 is the outer lane, SUMO's index 0 (right-
hand traffic on a left curve), lane 2 the inner one, index 1. Everything inside the product works
with SUMO's 0-based indices; scenario files, traces and events speak the paper's numbers.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np

#: A lane number or index, or an array of them (converted element-wise).
Lane = TypeVar("Lane", int, np.ndarray)


def paper_lane(index: Lane) -> Lane:
    """The paper's lane number of SUMO lane ``index`` (0-based): ``index + 1``."""
    return index + 1


def paper_lane_to_index(lane: Lane) -> Lane:
    """SUMO's 0-based lane index of the paper's lane number ``lane``: ``lane - 1``."""
    return lane - 1
