"""Uploading a mission, from the ground station's side of the protocol (mavlink.io's mission service).

Socket-free, like gcs.pilot: step(state, now_s) returns what to send now. MISSION_COUNT first (sent
again after COUNT_RETRY_S without a request, COUNT_TRIES times in all); then each MISSION_REQUEST_INT
or MISSION_REQUEST is answered with that MISSION_ITEM_INT, as QGroundControl answers (a PX4 link
starts in float mode and switches to INT at the first MISSION_ITEM_INT: the positions keep their
1e-7 degree, never float32's decimetres); the vehicle's MISSION_ACK ends it. Silence for
TRANSFER_TIMEOUT_S during the transfer fails it.
"""

from gcs.mav import mavlink
from gcs.missionfile import PlanItem
from gcs.names import enum_name
from gcs.outgoing import MissionCount, MissionItem, Outgoing

COUNT_RETRY_S = 1.5
"""The spec's default timeout before MISSION_COUNT is sent again."""
COUNT_TRIES = 5
TRANSFER_TIMEOUT_S = 5.0


class MissionUploader:
    def __init__(self, items: tuple[PlanItem, ...]):
        self.items = items
        self.finished = False
        self._count_sent_s: float | None = None
        self._tries = 0
        self._last_heard_s: float | None = None

    def step(self, state, now_s: float) -> list[Outgoing]:
        mission = state.mission
        if self.finished:
            return []
        out: list[Outgoing] = []
        for seq in mission.requests:
            self._last_heard_s = now_s
            if 0 <= seq < len(self.items):
                out.append(MissionItem(seq, self.items[seq]))
        mission.requests.clear()
        if mission.ack is not None:
            self.finished = True
            mission.upload = "accepted" if mission.ack == mavlink.MAV_MISSION_ACCEPTED else \
                f"refused: {enum_name('MAV_MISSION_RESULT', mission.ack)}"
            return out
        if self._last_heard_s is None:
            if self._count_sent_s is None or now_s - self._count_sent_s >= COUNT_RETRY_S:
                if self._tries >= COUNT_TRIES:
                    self.finished = True
                    mission.upload = f"failed: no MISSION_REQUEST after {COUNT_TRIES} MISSION_COUNTs"
                    return out
                self._tries += 1
                self._count_sent_s = now_s
                mission.upload = "uploading"
                out.append(MissionCount(len(self.items)))
        elif now_s - self._last_heard_s > TRANSFER_TIMEOUT_S:
            self.finished = True
            mission.upload = f"failed: the vehicle went silent for {TRANSFER_TIMEOUT_S:g} s"
        return out
