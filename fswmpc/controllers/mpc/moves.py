"""The move parameterisation both MPCs write: parameter layout, free moves, reference moves, command
trajectories (the linear MPC's :func:`fswmpc.controllers.mpc.build_qp` and the nonlinear MPC's
:func:`fswmpc.controllers.nmpc.build_problem`).

Why one place: the nonlinear MPC is the linear MPC's problem plus the softening of the force, and
below the soften onset it must be exactly that problem (so the linear analysis of the MPC applies
to both). The pieces both write -- which samples a command can still reach, the move blocks, the
reference moves a static inverse of the model asks for, the commands over the horizon with their
rate-limit and bound rows -- are written here once; each builder only adds its own cost form and
rows (the linear MPC its scenarios, feedforward and bands; the nonlinear MPC its softened force).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fswmpc.controllers.observer import AugmentedModel


def move_block_lengths(steps: int, moves: int) -> tuple[int, ...]:
    """Lengths of ``moves`` blocks covering ``steps`` periods, short first, growing later.

    Within a block the move (rate) is constant, so every period still obeys
    the rate limit. ``moves == 0`` or ``moves >= steps`` gives one move per period.
    """
    if moves <= 0 or moves >= steps:
        return (1,) * steps
    expo = math.log(steps) / math.log(moves) if moves > 1 else 1.0
    ends = []
    last = 0
    for i in range(1, moves + 1):
        e = int(round(steps * (i / moves) ** expo))
        e = max(e, last + 1)
        e = min(e, steps - (moves - i))
        ends.append(e)
        last = e
    ends[-1] = steps
    return tuple(b - a for a, b in zip([0, *ends[:-1]], ends, strict=True))


def reach_table(aug: AugmentedModel, steps: int) -> np.ndarray:
    """reach[ch, out, j]: does command ``ch`` sent now change output ``out`` j+1 samples ahead?

    Output j+1 samples ahead sees the command u(k) iff C A^i B != 0 for some
    i <= j; the leading False entries are the delay.
    """
    nu, ny = aug.B.shape[1], aug.C.shape[0]
    reach = np.zeros((nu, ny, steps), bool)
    AiB = aug.B.copy()
    tol = 1e-12 * max(1.0, float(np.abs(aug.C).max()))
    for i in range(steps):
        hit = (np.abs(aug.C @ AiB) > tol).T  # (nu, ny)
        reach[:, :, i] = hit | (reach[:, :, i - 1] if i else False)
        AiB = aug.A @ AiB
    return reach


def checked_reach(aug: AugmentedModel, Ny: int) -> np.ndarray:
    """:func:`reach_table` over a horizon of ``Ny`` samples, refused if a command cannot show in it."""
    reach = reach_table(aug, Ny)
    if not reach.any(axis=0)[:, -1].all():
        raise ValueError(f"a horizon of {Ny} samples does not reach beyond the delays")
    return reach


def free_move_count(seen: np.ndarray, Ny: int) -> int:
    """Samples over which a command is free: the horizon less the longer delay (``seen[out, j]``: some
    command reaches output ``out`` j+1 samples ahead); a later command could not show in the horizon."""
    dead = int(max(np.argmax(seen[o]) for o in range(seen.shape[0])))
    return Ny - dead


@dataclass(frozen=True)
class ParamLayout:
    """Where each group sits in the parameter vector p of the QP maps.

    p = [x_a (estimates: one per scenario, each of nxa / scenarios states), u_prev (2),
    T* (Ny), F* (Ny), w program (Nu), z program (Nu), u_lo (2), u_hi (2), y_hi (2),
    with ``feedforward`` w feedforward (Ny + 1), z feedforward (Ny + 1), and with several
    scenarios the bands (T low, T high, F low, F high; Ny each)], all deviations from the values at
    start; a feedforward's first value is the one inside u_prev.
    """

    nxa: int
    Ny: int
    Nu: int
    scenarios: int = 1
    bands: bool = False
    feedforward: bool = True

    def _at(self, i: int, n: int) -> slice:
        return slice(i, i + n)

    def xa_of(self, s: int) -> slice:
        """The estimate of scenario ``s``."""
        n = self.nxa // self.scenarios
        return self._at(s * n, n)

    @property
    def xa(self) -> slice:
        return self._at(0, self.nxa)

    @property
    def u_prev(self) -> slice:
        return self._at(self.nxa, 2)

    @property
    def r_T(self) -> slice:
        return self._at(self.nxa + 2, self.Ny)

    @property
    def r_F(self) -> slice:
        return self._at(self.nxa + 2 + self.Ny, self.Ny)

    def program(self, ch: int) -> slice:
        return self._at(self.nxa + 2 + 2 * self.Ny + ch * self.Nu, self.Nu)

    @property
    def u_lo(self) -> slice:
        return self._at(self.nxa + 2 + 2 * self.Ny + 2 * self.Nu, 2)

    @property
    def u_hi(self) -> slice:
        return self._at(self.nxa + 4 + 2 * self.Ny + 2 * self.Nu, 2)

    @property
    def y_hi(self) -> slice:
        return self._at(self.nxa + 6 + 2 * self.Ny + 2 * self.Nu, 2)

    @property
    def _fwd_size(self) -> int:
        return 2 * (self.Ny + 1) if self.feedforward else 0

    def fwd(self, ch: int) -> slice:
        if not self.feedforward:
            raise IndexError("this layout has no feedforward")
        return self._at(self.nxa + 8 + 2 * self.Ny + 2 * self.Nu + ch * (self.Ny + 1), self.Ny + 1)

    def band(self, o: int, side: int) -> slice:
        """Multi-stage only: the band output ``o`` must stay below (side 1) or above (side 0) over the horizon."""
        if not self.bands:
            raise IndexError("this layout has no bands (one scenario)")
        return self._at(self.nxa + 8 + 2 * self.Ny + 2 * self.Nu + self._fwd_size + (2 * o + side) * self.Ny, self.Ny)

    @property
    def size(self) -> int:
        return self.nxa + 8 + 2 * self.Ny + 2 * self.Nu + self._fwd_size + (4 * self.Ny if self.bands else 0)


def reference_moves(
    aug: AugmentedModel,
    seen: np.ndarray,
    p: ca.SX,
    lay: ParamLayout,
    xa0: ca.SX,
    closed: tuple[bool, bool],
    h: int,
    Ts: float,
) -> tuple[list[ca.SX], ca.SX, list[int]]:
    """The moves a static inverse of the model makes to follow the previewed set-points (each
    aligned with its output's delay ``lag``), spread over a centred window of 2 ``h`` + 1 samples
    (a set-point step asks for a ramp, not a jump), plus ``ff``, the moves that follow the
    estimated disturbance ramps. Moves are penalised relative to these, so following the preview
    costs little while feedback corrections are damped by the move weights: robustness to model
    mismatch without giving up tracking. Returns (du_ref per free sample, ff, lag)."""
    Ny, Nu = lay.Ny, lay.Nu
    u_prev, refs = p[lay.u_prev], (p[lay.r_T], p[lay.r_F])
    ff = -Ts * xa0[aug.slope.start : aug.slope.stop]
    nxp = aug.nx_plant
    G0 = aug.C[:, :nxp] @ np.linalg.solve(np.eye(nxp) - aug.A[:nxp, :nxp], aug.B[:nxp])
    lag = [int(np.argmax(seen[o])) for o in (0, 1)]

    def u_ref(j: int) -> ca.SX:
        """Commands that hold the set-points reached j samples after now, statically."""
        r = [refs[o][min(max(j + lag[o], 0), Ny - 1)] for o in (0, 1)]
        other = [p[lay.program(ch)][min(max(j, 0), Nu - 1)] if j >= 0 else u_prev[ch] for ch in (0, 1)]
        if closed[0] and closed[1]:
            return ca.mtimes(ca.DM(np.linalg.inv(G0)), ca.vertcat(*r))
        if closed[0]:
            return ca.vertcat((r[0] - G0[0, 1] * other[1]) / G0[0, 0], 0)
        return ca.vertcat(0, (r[1] - G0[1, 0] * other[0]) / G0[1, 1])

    du_ref = [(u_ref(j + h) - u_ref(j - h - 1)) / (2 * h + 1) + ff for j in range(Nu)]
    return du_ref, ff, lag


@dataclass(frozen=True)
class BlockMove:
    """One move block of a closed loop: its variable (in units of the rate limit over one period),
    the command at its end (a bound row there: linear in between) and its periods' move errors
    against the reference moves, in units of the rate limit (what the move weight prices)."""

    ch: int
    index: int
    v: ca.SX
    end: ca.SX
    errors: tuple[ca.SX, ...]


def command_trajectories(
    p: ca.SX,
    lay: ParamLayout,
    closed: tuple[bool, bool],
    blocks: tuple[int, ...],
    move: list,
    scale: np.ndarray,
    du_ref: list[ca.SX],
    ff: ca.SX,
    tail: list | None = None,
) -> tuple[list[list[ca.SX]], list[BlockMove]]:
    """Each channel's command u_c(j), j = 0 .. Ny-1, as expressions: a closed loop's from its move
    blocks (``move[ch][b]``: the block's variable; du = scale v), then at the disturbance-following
    rate ``ff`` beyond the free samples (plus ``tail[ch][k]``, e.g. the feedforward's own moves); an
    open loop's is its program. Also every block of the closed loops (:class:`BlockMove`)."""
    Ny, Nu = lay.Ny, lay.Nu
    u_prev = p[lay.u_prev]
    traj: list[list[ca.SX]] = [[], []]
    moves: list[BlockMove] = []
    for ch in (0, 1):
        if not closed[ch]:
            prog = p[lay.program(ch)]
            traj[ch] = [prog[min(j, Nu - 1)] for j in range(Ny)]
            continue
        prev = u_prev[ch]
        for b, L in enumerate(blocks):
            v = move[ch][b]
            du = scale[ch] * v
            end = prev + L * du
            errors = []
            for step in range(L):
                traj[ch].append(prev + (step + 1) * du)
                errors.append((du - du_ref[len(traj[ch]) - 1][ch]) / scale[ch])
            moves.append(BlockMove(ch, b, v, end, tuple(errors)))
            prev = end
        for k in range(Ny - Nu):
            u = prev + (k + 1) * ff[ch]
            traj[ch].append(u if tail is None else u + tail[ch][k])
    return traj, moves
