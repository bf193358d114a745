"""The thruster map read from the ESC nodes on the bus, checked against the configured layout.

Pure: the ESCs found (node id, ``esc_index``, ``ctl_dir``) in, the reasons arming must wait out.
"""

from __future__ import annotations

from collections import defaultdict

from drivers.esc_nodes import EscFound


def layout_problems(found: list[EscFound], expected_direction: tuple[int, ...]) -> list[str]:
    """Why the ESCs on the bus do not drive the layout: an index missing, doubled or outside it,
    or a direction other than the layout's. Empty when they do, one ESC per index."""
    count = len(expected_direction)
    by_index: dict[int, list[EscFound]] = defaultdict(list)
    problems: list[str] = []
    for esc in sorted(found, key=lambda e: e.node_id):
        if 0 <= esc.esc_index < count:
            by_index[esc.esc_index].append(esc)
        else:
            problems.append(f"ESC node {esc.node_id} index {esc.esc_index} not in 0-{count - 1}")
    for index in range(count):
        escs = by_index.get(index, [])
        if not escs:
            problems.append(f"ESC {index} missing")
        elif len(escs) > 1:
            problems.append(f"ESC {index} on nodes " + ",".join(str(e.node_id) for e in escs))
        elif escs[0].direction is not None and escs[0].direction != expected_direction[index]:
            problems.append(f"ESC {index} (node {escs[0].node_id}) ctl_dir {escs[0].direction}")
    return problems
