"""Named blocks along one axis of the compiled arrays, declared in order: offsets are derived.

The driver's arrays (:mod:`.layout`) and the streaming metrics' (:mod:`.accumulate`) are
indexed by named rows. Each axis is declared once as a :class:`Blocks`: its names and widths in
order. The offsets follow from the order, so no number is typed by hand and two names cannot
share a row; a name declared twice is an error.
"""

from __future__ import annotations


class Blocks:
    """The named blocks of one array axis.

    Parameters
    ----------
    axis
        What the axis is, for messages (``"P"``, ``"sums"``).
    *fields
        ``"name"`` (one row) or ``("name", width)``, in order along the axis.
    """

    def __init__(self, axis: str, *fields) -> None:
        self.axis = axis
        self.offsets: dict[str, int] = {}
        self.widths: dict[str, int] = {}
        size = 0
        for field in fields:
            name, width = (field, 1) if isinstance(field, str) else field
            if name in self.offsets:
                raise ValueError(f"{axis}: block '{name}' is declared twice")
            if int(width) < 1:
                raise ValueError(f"{axis}: block '{name}' has width {width}")
            self.offsets[name], self.widths[name] = size, int(width)
            size += int(width)
        self.size = size

    def __call__(self, *names: str):
        """The offsets of ``names`` (one int for one name, else a tuple), for module constants."""
        missing = [name for name in names if name not in self.offsets]
        if missing:
            raise KeyError(f"{self.axis}: no block {', '.join(missing)}; declared: {', '.join(self.offsets)}")
        found = tuple(self.offsets[name] for name in names)
        return found[0] if len(found) == 1 else found

    def rows(self) -> list[tuple[str, int, int]]:
        """``(name, offset, width)`` of every block, in order (for documentation and checks)."""
        return [(name, self.offsets[name], self.widths[name]) for name in self.offsets]

    def __repr__(self) -> str:
        return f"Blocks({self.axis!r}, size {self.size}: " + ", ".join(
            f"{name}[{o}]" if w == 1 else f"{name}[{o}:{o + w}]" for name, o, w in self.rows()) + ")"
