"""Which power rails of a Tegra board to count (tegrastats and the INA3221 sysfs)."""

from __future__ import annotations

from ..errors import RailError

# Module-input rails: the whole module's power. Each already includes the board's
# other rails, so a total is never added to them.
TOTAL_RAILS = ("VDD_IN", "POM_5V_IN")


def select_rails(available: list[str], requested: tuple[str, ...], totals: tuple[str, ...], source: str) -> list[str]:
    listing = ", ".join(available) or "none"
    if requested:
        unknown = [r for r in requested if r not in available]
        if unknown:
            raise RailError(f"rail {unknown[0]} is not in the {source} output (rails: {listing}): fix --rail")
        total = [r for r in requested if r in TOTAL_RAILS or r in totals]
        if total and len(requested) > 1:
            raise RailError(
                f"{total[0]} is the module input and already includes {', '.join(r for r in requested if r != total[0])}: "
                f"count it alone (--rail {total[0]})"
            )
        return list(requested)
    for rail in totals:
        if rail in available:
            return [rail]
    if not totals:
        raise RailError(
            f"the target names no module-input rail for this board; the {source} output shows {listing}: "
            "name the rails to count with --rail (repeatable), or measure the supply with an external "
            "meter (--meter csv:PATH)"
        )
    raise RailError(
        f"the {source} output has no module-input rail ({' or '.join(totals)}); this board reports {listing}: "
        "name the rails to count with --rail (repeatable), knowing they may not cover the whole module, "
        "or measure the supply with an external meter (--meter csv:PATH)"
    )
