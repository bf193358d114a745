"""The sonar-loss failsafe of the companion, which can act on the FC only by asking for a mode.

The loss is declared, repeated and its contacts dropped as in ``ukwial autopilot``
(:class:`autopilot.sonar_failsafe.SonarFailsafe`, the same ``FS_SONAR_*`` parameters). ArduSub owns
the speed (its DO_CHANGE_SPEED takes positive speeds only), so both acting settings ask the FC for
POSHOLD while it flies AUTO or our GUIDED: 2 asks for AUTO again at the mission item it flew when the
sonar returns (unless someone changed the mode meanwhile), 3 leaves it holding. A takeover under way
is suspended first, so the FC's change of mode is not taken for the operator's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.companion.fc_view import FcView
from autopilot.companion.takeover import Takeover, mode_command
from autopilot.modes import Mode
from autopilot.sonar_failsafe import ACTIONS, SonarFailsafe, SonarFailsafeParams
from autopilot.vehicle import VehicleCore


@dataclass
class CompanionSonarFailsafe(SonarFailsafe):
    view: FcView | None = None
    takeover: Takeover | None = None
    outbox: list[Any] = field(default_factory=list)  # for the FC, taken by the app each pass
    _resume_seq: int | None = None  # action 2: the item to resume at, while the FC holds for us

    def take_outbox(self) -> list[Any]:
        out, self.outbox = self.outbox, []
        return out

    def _act(self, core: VehicleCore, p: SonarFailsafeParams) -> str:
        v, takeover = self.view, self.takeover
        assert v is not None and takeover is not None
        if not v.armed or p.enable == 1 or v.mode not in (Mode.AUTO, Mode.GUIDED):
            return ACTIONS[1]
        takeover.suspend("sonar lost, FC to POSHOLD")
        self.outbox.append(mode_command(v, Mode.POSHOLD))
        self._resume_seq = v.current_seq if p.enable == 2 else None
        return "FC to POSHOLD"

    def _restore(self, core: VehicleCore) -> str:
        v, seq, self._resume_seq = self.view, self._resume_seq, None
        assert v is not None
        if seq is None or v.mode != Mode.POSHOLD or not v.armed:
            return ""
        self.outbox += [
            mavlink.MAVLink_mission_set_current_message(v.system_id, v.component_id, seq),
            mode_command(v, Mode.AUTO),
        ]
        return f": FC to AUTO at item {seq}"
