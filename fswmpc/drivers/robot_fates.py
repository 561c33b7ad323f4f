"""The fate of every command on the robot link: ok, refused, lost or late (docs/protocols/robot.md).

:class:`CommandFates` is the bookkeeping of :class:`~fswmpc.drivers.robot.SerialRobotLink`, kept
apart from its port and its threads: when each command went out, the replies that came, the
commands whose fate is not known yet, those already reported lost, and the outcomes not yet
collected by ``ack_outcomes``. A command is lost only when a look at the port made after its
deadline (``sent + ack_timeout_s``) did not find its reply; a reply counts in time when the look
before the one that found it was made by the deadline. The link holds its condition around
every call, so the reader thread and the control thread see one account.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field

from fswmpc.drivers.config import RobotConfig
from fswmpc.drivers.interfaces import AckOutcome, RobotAck
from fswmpc.drivers.robot_protocol import RobotNak

KEEP = 512  # acknowledgements / send times / lost commands remembered
KEEP_OUTCOMES = 4096  # outcomes not yet collected by ack_outcomes() (the oldest are dropped)


@dataclass
class RobotLinkStats:
    """Counters of the robot link; latencies are command sent -> ACK received [s]."""

    sent: int = 0  # commands: CMD, RET and SPN (heartbeats apart)
    acked: int = 0
    refused: int = 0
    lost: int = 0  # acknowledgement not received within ack_timeout_s (once per command)
    late: int = 0  # acknowledgements that came for a command already counted lost
    heartbeats_sent: int = 0
    heartbeats_received: int = 0
    frames: int = 0
    bad_frames: int = 0
    garbage_bytes: int = 0
    link_losses: int = 0
    latencies_s: collections.deque = field(default_factory=lambda: collections.deque(maxlen=100_000))


class CommandFates:
    """What became of each command sent (see module docstring); counts ``lost`` and ``late`` in ``stats``."""

    def __init__(self, config: RobotConfig, stats: RobotLinkStats) -> None:
        self.config = config
        self.stats = stats
        self.sent_at: collections.OrderedDict[int, float] = collections.OrderedDict()
        self.replies: collections.OrderedDict[int, RobotAck | RobotNak] = collections.OrderedDict()
        self.pending: collections.OrderedDict[int, float] = collections.OrderedDict()  # sent, fate unknown
        self.lost: collections.OrderedDict[int, float] = collections.OrderedDict()  # reported lost, no reply yet
        self.outcomes: collections.deque[AckOutcome] = collections.deque(maxlen=KEEP_OUTCOMES)

    def sent(self, seq: int, now: float) -> None:
        """``seq`` goes out at ``now``: what its number meant before a wrap-around is forgotten."""
        self.replies.pop(seq, None)
        self.lost.pop(seq, None)
        stale = self.pending.pop(seq, None)
        if stale is not None:  # (cannot be: at most KEEP are pending)
            self.mark_lost(seq, stale)
        self.sent_at[seq] = now
        self.pending[seq] = now
        while len(self.sent_at) > KEEP:
            self.sent_at.popitem(last=False)
        while len(self.pending) > KEEP:  # cannot happen at the control rate; bounded anyway
            old, sent = self.pending.popitem(last=False)
            self.mark_lost(old, sent)

    def unsent(self, seq: int) -> None:
        """The write of ``seq`` failed: it never went out, so it has no fate to report."""
        self.pending.pop(seq, None)

    def mark_lost(self, seq: int, sent: float) -> None:
        self.stats.lost += 1
        self.lost[seq] = sent
        while len(self.lost) > KEEP:
            self.lost.popitem(last=False)
        self.outcomes.append(AckOutcome(seq, "lost", sent + self.config.ack_timeout_s))

    def sweep(self, looked_at: float) -> None:
        """Declare lost every pending command whose reply the look at ``looked_at`` (past its deadline) did not find."""
        timeout = self.config.ack_timeout_s
        while self.pending:
            seq, sent = next(iter(self.pending.items()))
            if sent + timeout >= looked_at:
                break  # sent in order, so deadlines are in order
            del self.pending[seq]
            self.mark_lost(seq, sent)

    def reply(self, seq: int, answer: RobotAck | RobotNak, t: float, since: float) -> None:
        """The ACK or NAK ``answer`` to ``seq``, read at ``t`` and arrived after ``since``: its fate, and kept."""
        code = answer.code if isinstance(answer, RobotNak) else ""
        self.replies[seq] = answer
        sent = self.pending.pop(seq, None)
        if sent is not None:
            if since <= sent + self.config.ack_timeout_s:  # it may have come in time
                kind = "refused" if code else "ok"
                self.outcomes.append(AckOutcome(seq, kind, t, t - sent, code))
                return
            self.mark_lost(seq, sent)  # past its deadline before anyone swept it
        sent = self.lost.pop(seq, None)
        if sent is not None:
            self.stats.late += 1
            self.outcomes.append(AckOutcome(seq, "late", t, t - sent, code))

    def trim(self) -> None:
        """Forget the oldest replies beyond the :data:`KEEP` newest."""
        while len(self.replies) > KEEP:
            self.replies.popitem(last=False)

    def collect(self, looked_at: float) -> list[AckOutcome]:
        """The outcomes not yet collected (after a :meth:`sweep` at ``looked_at``), in the order found."""
        self.sweep(looked_at)
        out = list(self.outcomes)
        self.outcomes.clear()
        return out
