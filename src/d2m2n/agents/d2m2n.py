"""The D2M2N agent (paper §IV; docs/memory.md): Memory Maintenance + VIN, fully decentralized.

Every robot keeps a memory of ``C`` floats (the paper's ``H``; ``h`` in the memory's config). Each step it encodes its own observation, folds it
into its memory, then folds in the memories its neighbours held after the previous step (their
messages, ascending id), decodes its belief ``b = sigmoid(D(m))`` and plans with the VIN on it.
Nothing else is shared: a message is ``C`` float32 numbers, or ``C`` codes of
``message_bits`` bits (:class:`~d2m2n.models.memory.MessageCodec`). Choices beyond the paper, each an
option (the measurements behind every default: docs/memory.md):

- ``belief``: the VIN reads the belief thresholded at ``threshold`` (default) or the
  probabilities (``prob``); ``exact`` is a diagnostic: the Oracle's exact shared belief.
- ``trust_observation`` (default on): the robot also plans on what it has read itself in the
  last ``recent`` steps (a rolling buffer, like a local costmap): per cell, the strict majority
  of those readings overrides the decoded belief, and its move mask never enters a cell they
  call occupied at least half the time while another move is left. A robot that finds its
  readings noisy (``NOISY``) asks for a clearer free majority and plans around ties.
- ``repair`` (default on): every leg is reachable, so a belief that cuts the robot off from its
  goal holds wrong walls; it then plans on the more confident decoded walls only, rung by rung
  (``REPAIR_THRESHOLDS``), until a path opens.

``d2m2n-own`` (a separate agent name) also keeps each robot's own map of everything it has seen
(the majority of its readings) and plans on that wherever it has looked; the decoded memory
fills in only the cells it knows of through messages, thresholded high. The messages are the
same ``C`` floats.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from d2m2n.agents.oracle import belief_scores, plan_on_beliefs
from d2m2n.agents.planning import RADIUS, LocalPlanner, check_vin_scope, uses_window
from d2m2n.checkpoints import default_message_bits, load_memory
from d2m2n.configs import check_choice
from d2m2n.configs.evaluate import BELIEFS
from d2m2n.errors import D2M2NError
from d2m2n.models.grid_crops import CROPS_FROM, decode_changed
from d2m2n.world.coordination import rank_with_wait
from d2m2n.world.expert import reachable
from d2m2n.world.grid import ACTIONS, moves_at, share_beliefs
from d2m2n.world.sim import StepInput, WorldConfig

THRESHOLDS = {"threshold": 0.95, "own_threshold": 0.95}
"""Thresholds on the decoded belief when the memory's card has no ``planning`` entry (the ones
measured best for the shipped H = 32 memory); a card's ``planning`` entry holds its own."""
NOISY = 0.025
"""A robot whose buffered readings disagree with their cells' majority more often than this
knows its sensor is noisy (never at p = 0): its move mask asks for two free readings more than
occupied ones before it enters a cell, and it plans around the cells its readings tie on."""
RECENT = 16
"""Steps of its own readings a D2M2N robot plans on beside its decoded memory (module
docstring); ``d2m2n-own`` keeps all of them."""
REPAIR_THRESHOLDS = (0.9, 0.97, 0.99, 0.999, float("inf"))
"""``repair``: the thresholds tried in turn on a robot whose belief cuts its goal off; ``inf``
keeps no decoded wall (only the robot's own readings)."""


_RANGES: dict[str, tuple] = {}


def _ranges(path: str, mm):
    """The quantiser's ranges of the memory at ``path`` (calibrated once per process)."""
    from d2m2n.models.memory import message_ranges

    if path not in _RANGES:
        _RANGES[path] = message_ranges(mm)
    return _RANGES[path]


class D2M2NAgent:
    """MM + VIN for every robot, batched over episodes and robots."""

    def __init__(
        self,
        checkpoint: str | Path = "default",
        memory: str | Path = "default",
        dataset: str | None = None,
        size: int | None = None,
        device: str = "cpu",
        belief: str = "threshold",
        trust_observation: bool = True,
        corner_cutting: bool = True,
        k: int | None = None,
        own_map: bool = False,
        threshold: float | None = None,
        reuse_plans: bool = True,
        repair: bool = True,
        recent: int | None = None,
        message_bits: int | None = None,
        messages: str = "full",
        vin_scope: str = "auto",
        grids: np.ndarray | None = None,
        **_: object,
    ) -> None:
        from d2m2n.agents.vin import VINAgent
        from d2m2n.world.comms import check_messages

        if grids is not None:
            shape = tuple(int(x) for x in np.shape(grids)[1:])
        elif size is not None:
            shape = (size, size)
        else:
            raise D2M2NError("the D2M2N agent needs the map size (or the maps)")
        side = shape[0] if shape[0] == shape[1] else max(shape)
        check_vin_scope(vin_scope)
        check_messages(messages)
        check_choice(belief, BELIEFS, "belief")
        self.bfs = str(checkpoint) == "bfs"  # BFS on the decoded belief instead of the VIN
        self.local = None  # the VIN in a window around each robot (d2m2n.agents.planning), or None
        self.vin = None
        if not self.bfs and uses_window(vin_scope, shape):
            self.vin = VINAgent(
                checkpoint,
                dataset or "complex",
                2 * RADIUS + 1,
                device,
                k,
                corner_cutting=corner_cutting,
            )
            self.local = LocalPlanner(self.vin.model, RADIUS, corner_cutting)
        elif not self.bfs:
            self.vin = VINAgent(
                checkpoint, dataset or "complex", side, device, k, corner_cutting=corner_cutting
            )
        self.vin_scope = "local" if self.local is not None else "full"
        self.mm, self.mm_card, self.memory_path = load_memory(memory, shape, device)
        self.path = "bfs" if self.bfs else self.vin.path
        self.device = torch.device(device)
        self.belief_kind = belief
        self.trust_observation = trust_observation
        self.corner_cutting = corner_cutting
        self.own_map = own_map
        if threshold is None:  # the memory's own calibration, if its card has one
            key = "own_threshold" if own_map else "threshold"
            threshold = float(self.mm_card.get("planning", {}).get(key, THRESHOLDS[key]))
        self.threshold = threshold
        self.reuse_plans = reuse_plans
        self.repair = repair
        if own_map and recent is not None:
            raise D2M2NError("d2m2n-own plans on all its readings; recent is for d2m2n")
        if recent is not None and recent < 1:
            raise D2M2NError(f"recent must be at least 1 step (what it sees now), got {recent}")
        self.recent = None if own_map else recent or RECENT  # None: every reading of the episode
        self.codec = None  # messages as C float32, or quantised to message_bits bits a value
        if message_bits is None:  # the default memory's own (8 bits at 16x16), else float32
            message_bits = default_message_bits(memory, side)
        if message_bits is not None:
            from d2m2n.models.memory import MessageCodec

            self.codec = MessageCodec(message_bits, *_ranges(str(self.memory_path), self.mm))
        self.message_bits = message_bits  # None: float32
        self.messages = messages  # full, or delta: the blocks changed since the last contact
        self.links = None
        self.memory: torch.Tensor | None = None
        self.last_belief: np.ndarray | None = None  # (N, R, H, W) float32, for pictures

    def reset(
        self, n: int, robots: int, shape: tuple[int, int], world: WorldConfig | None = None
    ) -> None:
        if tuple(shape) != self.mm.cfg.shape:
            h, w = self.mm.cfg.shape
            raise D2M2NError(f"memory module is for {h}x{w} maps, got {shape[0]}x{shape[1]}")
        with torch.no_grad():
            m0 = self.mm.initial(1, self.device)  # (1, C)
        self.memory = m0.expand(n * robots, -1).reshape(n, robots, -1).clone()
        # On large maps a grid memory runs on crops (d2m2n.models.grid_crops): each view encoded
        # around itself, and only the tiles near changed embedding cells decoded again, from
        # the embedding the last decoded logits belong to.
        self.crops = self.mm.cfg.kind == "grid" and min(shape) >= CROPS_FROM
        self.m0 = m0[0] if self.crops else None
        if self.crops:
            with torch.no_grad():
                logits0 = self.mm.decode(m0)[0]
            self.decoded = self.memory.clone()
            self.logits = logits0.expand(n, robots, *shape).clone()
        self.last_belief = np.zeros((n, robots, *shape), np.float32)
        self.exact = np.zeros((n, robots, *shape), bool)
        # Own readings of each cell over the last `recent` steps (all of them for d2m2n-own),
        # and how many said "occupied"; the readings of those steps are kept to be subtracted.
        self.seen = np.zeros((n, robots, *shape), np.int16)
        self.occupied = np.zeros((n, robots, *shape), np.int16)
        t = self.recent or 0
        self.past_window = np.zeros((n, robots, t, *shape), bool)
        self.past_obs = np.zeros((n, robots, t, *shape), np.uint8)
        # The VIN's last input and dense logits per robot: an unchanged input (belief and goal)
        # gives the same logits everywhere, so they are read off at the new cell, not recomputed.
        # (The local planner's window is recomputed every step: it moves with the robot.)
        cached = (n, robots) if self.local is None else (0, 0)
        self.plan_input = torch.full((*cached, *shape), -1.0, device=self.device)
        self.plan_goal = torch.full((*cached, 2), -1, dtype=torch.long, device=self.device)
        self.plan_logits = torch.zeros((*cached, 8, *shape), device=self.device)
        if self.messages == "delta":
            from d2m2n.world.comms import DeltaLinks

            with torch.no_grad():
                first = m0 if self.codec is None else self.codec(m0)
            bits = 32 if self.codec is None else self.codec.bits
            first = self._blocks(first[None])[0, 0]
            self.links = DeltaLinks(n, robots, first, first.shape[-1] * bits)

    def _blocks(self, m: torch.Tensor) -> np.ndarray:
        """Messages ``(B, R, C)`` cut into the blocks an incremental message patches
        ``(B, R, blocks, L)``: a grid memory's cells (``h`` values each), else one block."""
        b, r, c = m.shape
        if self.mm.cfg.kind == "grid":
            m = m.view(b, r, self.mm.cfg.h, -1).transpose(-1, -2)
        else:
            m = m.view(b, r, 1, c)
        return m.cpu().numpy()

    def message_stats(self) -> dict | None:
        """Measured bytes of the incremental messages sent so far (``None``: full messages)."""
        return None if self.links is None else self.links.stats()

    def message_bytes(self) -> int:
        c = self.mm.embedding_size
        if self.codec is not None:
            return self.codec.message_bytes(c)
        return 4 * c  # C float32 numbers

    @torch.no_grad()
    def beliefs(self, step: StepInput) -> torch.Tensor:
        """Update the memories of the robots in ``step``; their decoded beliefs ``(B, R, H, W)``."""
        self._record_readings(step)
        if self.belief_kind == "exact":
            self.exact[step.episodes] = share_beliefs(
                self.exact[step.episodes], step.obs, step.neighbours
            )
            return torch.from_numpy(self.exact[step.episodes]).to(self.device, torch.float32)
        e = torch.from_numpy(step.episodes).to(self.device)
        prev = self.memory[e]  # (B, R, C): also the messages neighbours receive now
        sent = prev if self.codec is None else self.codec(prev)  # what a neighbour decodes
        if self.links is not None:  # the receivers rebuild `sent` exactly; count the bytes
            self.links.step(step.t, step.episodes, self._blocks(sent), step.neighbours)
        obs = torch.from_numpy(step.obs).to(self.device, torch.float32)
        adj = torch.from_numpy(step.neighbours).to(self.device)
        new = self.mm.step(prev, obs, sent, adj, self.m0)
        alive = torch.from_numpy(step.alive).to(self.device)[..., None]
        self.memory[e] = torch.where(alive, new, prev)  # failed robots keep (and send) nothing new
        b, r = step.obs.shape[:2]
        flat = new.reshape(b * r, -1)
        if self.crops:
            shape = self.logits.shape[2:]
            logits = decode_changed(
                self.mm, flat, self.decoded[e].flatten(0, 1), self.logits[e].flatten(0, 1)
            ).view(b, r, *shape)
            self.decoded[e], self.logits[e] = new, logits
        else:
            logits = self.mm.decode(flat).view(b, r, *obs.shape[2:])
        prob = torch.sigmoid(logits)
        self.last_belief[step.episodes] = prob.cpu().numpy()
        return prob

    def _record_readings(self, step: StepInput) -> None:
        """Add this step's readings to the robots' counts; with a finite ``recent``, drop the
        readings of ``recent`` steps ago."""
        e, window = step.episodes, step.window
        obs = step.obs & window  # outside the window there is no reading
        if self.recent is not None:
            slot = step.t % self.recent
            self.seen[e] -= self.past_window[e, :, slot]
            self.occupied[e] -= self.past_obs[e, :, slot]
            self.past_window[e, :, slot], self.past_obs[e, :, slot] = window, obs
        self.seen[e] += window
        self.occupied[e] += obs

    @torch.no_grad()
    def act(self, step: StepInput) -> np.ndarray:
        out = np.zeros(step.acting.shape, np.int64)
        if self.bfs:
            bi, ri, maps, pos, goal = self._bfs_maps(step)
            out[bi, ri] = plan_on_beliefs(maps, pos, goal, self.corner_cutting)
            return out
        bi, ri, logits, _ = self._logits(step)
        if bi.size:
            out[bi, ri] = logits.argmax(1).cpu().numpy()
        return out

    @torch.no_grad()
    def scores(self, step: StepInput) -> np.ndarray:
        """Option scores ``(B, R, 9)`` (see :mod:`d2m2n.world.coordination`): the VIN's logits at the
        robot's cell, and "wait" above the moves into cells the VIN does not value higher
        than its own (a cell's value: its best logit)."""
        out = np.zeros(step.acting.shape + (9,))
        if self.bfs:  # BFS distances on the belief, as the Oracle ranks its options
            bi, ri, maps, pos, goal = self._bfs_maps(step)
            out[bi, ri] = belief_scores(maps, pos, goal, self.corner_cutting)
            return out
        bi, ri, logits, near = self._logits(step)
        if bi.size == 0:
            return out
        h, w = self.mm.cfg.shape
        pos = step.pos[bi, ri]
        cells = np.concatenate([pos[:, None, :], pos[:, None, :] + ACTIONS[None]], 1)  # (K, 9, 2)
        inside = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0)
        inside &= cells[..., 1] < w
        offsets = np.concatenate([[[0, 0]], ACTIONS]) + 1  # the 9 cells in the 3x3 block
        value = near.amax(1)[:, offsets[:, 0], offsets[:, 1]].cpu().numpy()  # (K, 9)
        value = np.where(inside, value, -np.inf)  # a cell's value: its best logit
        here, nxt = value[:, 0], value[:, 1:]
        out[bi, ri] = rank_with_wait(logits.cpu().numpy(), here, nxt)
        return out

    walls_vote = True
    """Its walls are estimates: a searching component takes those most members believe in."""

    def walls(self, step: StepInput) -> np.ndarray:
        """The cells each robot believes walls ``(B, R, H, W)`` after ``step`` (a stalled
        component searches on them): where it has readings of its own, their majority (a tie
        reads as a wall), elsewhere its decoded belief above the threshold; and the walls in
        its view now. A decoded wall on a cell the robot sees free is the memory's error: a
        search on it found no plan for two robots in the corridor they stood in."""
        e = step.episodes
        if self.belief_kind == "exact":
            return self.exact[e]
        n_seen, n_occ = self.seen[e], self.occupied[e]
        decoded = self.last_belief[e] > (self.threshold or 0.5)
        return np.where(n_seen > 0, 2 * n_occ >= n_seen, decoded) | (step.obs > 0)

    def read(self, step: StepInput) -> np.ndarray:
        """The cells ``(B, R, H, W)`` whose :meth:`walls` come from each robot's own readings."""
        if self.belief_kind == "exact":
            return np.ones_like(self.exact[step.episodes])
        return self.seen[step.episodes] > 0

    def _bfs_maps(self, step: StepInput):
        """``--planner bfs``: the acting robots, the walls of the maps they plan on (the VIN's
        input, above 0.5) and their positions and goals."""
        bi, ri, prob, cut, belief = self._planned_beliefs(step)
        maps = (belief > 0.5).cpu().numpy().astype(np.uint8)
        return bi, ri, maps, step.pos[bi, ri], step.goal[bi, ri]

    def _planned_beliefs(self, step: StepInput):
        """Update the memories from ``step``; the acting robots ``(bi, ri)``, their decoded
        beliefs ``(K, H, W)``, the threshold and the map they plan on (repaired)."""
        prob = self.beliefs(step)
        bi, ri = np.nonzero(step.acting)
        if bi.size == 0:
            empty = torch.zeros(0, *prob.shape[2:])
            return bi, ri, empty, None, empty
        prob = prob[torch.from_numpy(bi), torch.from_numpy(ri)]  # (K, H, W)
        pos, goal = step.pos[bi, ri], step.goal[bi, ri]
        cut = self.threshold if self.belief_kind == "threshold" else None
        belief = self._planning_map(prob, cut, step, bi, ri)
        if self.repair and self.belief_kind != "exact":
            # A goal cut off in the belief means wrong walls (every leg is reachable): trust
            # only the more confident decoded walls, rung by rung, until a path opens; the last
            # rung keeps only what the robot has seen itself (exact without noise).
            # A noisy robot that its own tied readings still cut off plans on their strict
            # majority after that.
            todo = np.flatnonzero(self._cut_off(belief, pos, goal))
            rungs = [(x, True) for x in REPAIR_THRESHOLDS if x > (cut or 0.5)]
            for t, ties in rungs + [(float("inf"), False)]:
                if todo.size == 0:
                    break
                rb = self._planning_map(prob[todo], t, step, bi[todo], ri[todo], ties)
                belief[todo] = rb
                todo = todo[self._cut_off(rb, pos[todo], goal[todo])]
        return bi, ri, prob, cut, belief

    def _logits(self, step: StepInput):
        """Update the memories from ``step``; the acting robots ``(bi, ri)``, their move logits
        ``(K, 8)`` (moves their readings rule out at ``-inf``) and the VIN's logits in the 3×3
        block around each robot ``(K, 8, 3, 3)`` (outside the map: ``-inf``)."""
        bi, ri, prob, cut, belief = self._planned_beliefs(step)
        if bi.size == 0:
            return bi, ri, torch.zeros(0, 8), torch.zeros(0, 8, 3, 3)
        pos, goal = step.pos[bi, ri], step.goal[bi, ri]
        if self.local is not None:
            near = self.local.near_logits(belief, goal, pos)
        else:
            goal_t = torch.from_numpy(goal).to(self.device)
            dense = self._dense_logits(step.episodes[bi], ri, belief, goal_t)
            near = F.pad(dense, (1, 1, 1, 1), value=-torch.inf)  # (K, 8, H+2, W+2)
            span = torch.arange(3, device=dense.device)
            p = torch.from_numpy(pos).to(dense.device)
            rows = (p[:, 0, None] + span)[:, :, None]
            cols = (p[:, 1, None] + span)[:, None, :]
            kk = torch.arange(bi.size, device=dense.device)[:, None, None]
            near = near.permute(0, 2, 3, 1)[kk, rows, cols].permute(0, 3, 1, 2)  # (K, 8, 3, 3)
        logits = near[:, :, 1, 1].clone()  # (K, 8)
        if self.trust_observation:
            legal = np.zeros((bi.size, 8), bool)
            for occupied in self._move_masks(prob, cut, step, bi, ri):  # most cautious first
                ok = moves_at(occupied, pos, self.corner_cutting)
                free = ~legal.any(1) & ok.any(1)
                legal[free] = ok[free]
            legal[~legal.any(1)] = True  # boxed in by its readings (noise): let the VIN choose
            logits = logits.masked_fill(torch.from_numpy(~legal).to(self.device), -torch.inf)
        return bi, ri, logits, near

    def _planning_map(
        self,
        prob: torch.Tensor,
        cut: float | None,
        step: StepInput,
        bi: np.ndarray,
        ri: np.ndarray,
        ties: bool = True,
    ) -> torch.Tensor:
        """The VIN's input ``(K, H, W)`` for the robots ``(bi, ri)`` from their decoded beliefs
        ``prob`` (thresholded at ``cut``; ``None``: the probabilities); ``ties``: a noisy
        robot plans around the cells its readings tie on, as its move mask does."""
        belief = prob if cut is None else (prob > cut).to(prob.dtype)
        if self.own_map or self.trust_observation:
            # its own majority vote wherever it has looked in the last `recent` steps (the whole
            # episode for d2m2n-own; the current view alone for recent = 1, exact without noise);
            # a robot that knows its sensor is noisy reads a tie as a wall (the move mask never
            # enters one: a plan through it is a plan the robot will not follow)
            n_seen, n_occ = self._readings(step, bi, ri)
            tie = (self._noisy(n_seen, n_occ) if ties else np.zeros(len(bi), bool))[:, None, None]
            belief = torch.where(
                torch.from_numpy(n_seen > 0).to(self.device),
                torch.from_numpy(2 * n_occ + tie > n_seen).to(belief),
                belief,
            )
        else:
            belief = belief.clone()
        pos, goal = step.pos[bi, ri], step.goal[bi, ri]
        k = np.arange(bi.size)
        belief[k, pos[:, 0], pos[:, 1]] = 0.0
        belief[k, goal[:, 0], goal[:, 1]] = 0.0
        return belief

    def _readings(self, step: StepInput, bi: np.ndarray, ri: np.ndarray):
        """Own readings ``(K, H, W)`` of each cell, and how many said "occupied"."""
        e = step.episodes[bi]
        return self.seen[e, ri], self.occupied[e, ri]

    @staticmethod
    def _noisy(n_seen: np.ndarray, n_occ: np.ndarray) -> np.ndarray:
        """Robots ``(K,)`` whose buffered readings disagree with their cells' majority more
        often than ``NOISY``: their sensor is noisy (never at p = 0)."""
        wrong = np.minimum(n_occ, n_seen - n_occ).sum((1, 2))  # readings off the majority
        return wrong > NOISY * np.maximum(n_seen.sum((1, 2)), 1)

    def _move_masks(
        self, prob: torch.Tensor, cut: float | None, step: StepInput, bi: np.ndarray, ri: np.ndarray
    ) -> list[np.ndarray]:
        """The occupancy maps ``(K, H, W)`` the move mask reads, the most cautious first, from
        the robots' own readings (``prob``, ``cut``: their decoded beliefs and threshold)."""
        n_seen, n_occ = self._readings(step, bi, ri)
        seen = n_seen > 0
        # a tie reads as occupied: under noise a wall read free as often as occupied is a
        # crash if entered, a free cell only a detour if avoided. A robot that knows its sensor
        # is noisy first asks for two free readings more than occupied ones (docs/memory.md).
        tie = (2 * n_occ >= n_seen) & seen
        noisy = self._noisy(n_seen, n_occ)[:, None, None]
        cautious = tie | (noisy & (2 * n_occ >= n_seen - 1) & seen)
        # a cell read once (the first step: nothing to vote with yet) that the decoded memory
        # calls a wall: most likely a wall the one reading missed
        once = (n_seen == 1) & (prob > (cut or 0.5)).cpu().numpy()
        return [cautious | once, cautious, tie]

    def _cut_off(self, belief: torch.Tensor, pos: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Robots ``(K,)`` whose goal their belief (walls: ``> 0.5``) leaves unreachable."""
        walls = (belief > 0.5).cpu().numpy().astype(np.uint8)
        return ~reachable(walls, goal, pos, self.corner_cutting)

    def _dense_logits(
        self, e: np.ndarray, r: np.ndarray, belief: torch.Tensor, goal: torch.Tensor
    ) -> torch.Tensor:
        """VIN logits ``(K, 8, H, W)``, recomputed only for robots whose input changed."""
        if not self.reuse_plans:
            return self.vin.logits(belief, goal)
        et, rt = torch.from_numpy(e).to(self.device), torch.from_numpy(r).to(self.device)
        same = (self.plan_input[et, rt] == belief).flatten(1).all(1) & (
            self.plan_goal[et, rt] == goal
        ).all(1)
        todo = torch.nonzero(~same).flatten()
        if todo.numel():
            fresh = self.vin.logits(belief[todo], goal[todo])
            te, tr = et[todo], rt[todo]
            self.plan_logits[te, tr] = fresh
            self.plan_input[te, tr] = belief[todo]
            self.plan_goal[te, tr] = goal[todo]
        return self.plan_logits[et, rt]


def d2m2n_bfs(**kw) -> D2M2NAgent:
    """The ``d2m2n-bfs`` agent: D2M2N planning with BFS on its decoded belief instead of the
    VIN (``--planner bfs``): what the learned planner adds, measured beside it."""
    return D2M2NAgent(**{**kw, "checkpoint": "bfs"})


def d2m2n_paper(**kw) -> D2M2NAgent:
    """The ``d2m2n-paper`` agent: D2M2N on the paper's memory setting (H = 32, float32
    messages: ``--memory paper``), the row E3–E5 keep beside the default memory."""
    memory = kw.get("memory", "default")
    return D2M2NAgent(**{**kw, "memory": "paper" if str(memory) == "default" else memory})


def d2m2n_own(**kw) -> D2M2NAgent:
    """The ``d2m2n-own`` agent: D2M2N with each robot's own map of what it saw (see above)."""
    kw.setdefault("belief", "threshold")
    return D2M2NAgent(own_map=True, **kw)
