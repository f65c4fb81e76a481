"""Named vertex loops on a garment: openings (boundary loops) and interior target rings."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FeatureKind = Literal["boundary", "interior"]
FEATURE_KINDS: tuple[str, ...] = ("boundary", "interior")


@dataclass(frozen=True)
class Feature:
    """A closed loop of mesh vertices with a name.

    Attributes:
        name: Unique name on its garment, e.g. ``"armhole"``.
        kind: ``"boundary"`` (an opening: every loop edge is a boundary edge) or
            ``"interior"`` (a ring of interior edges, e.g. a target ring or a seam).
        loop: Vertex indices in order around the loop; the last joins the first.
            Shape (k,), k >= 3.
        opening: For interior loops, the name of the feature this ring belongs to
            (the opening whose side geodesics propagate toward); None for boundary
            loops and for seams that belong to no opening.
    """

    name: str
    kind: FeatureKind
    loop: NDArray[np.int64] = field(repr=False)
    opening: str | None = None

    def __post_init__(self) -> None:
        loop = np.array(self.loop, dtype=np.int64).reshape(-1)
        loop.setflags(write=False)
        object.__setattr__(self, "loop", loop)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Feature):
            return NotImplemented
        return (
            self.name == other.name
            and self.kind == other.kind
            and self.opening == other.opening
            and np.array_equal(self.loop, other.loop)
        )

    __hash__ = None  # type: ignore[assignment]

    def to_json(self) -> dict[str, object]:
        """The feature as a JSON-ready dict."""
        out: dict[str, object] = {"name": self.name, "kind": self.kind, "loop": self.loop.tolist()}
        if self.opening is not None:
            out["opening"] = self.opening
        return out
