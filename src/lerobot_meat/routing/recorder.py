"""Collect MEAT's routing decisions with forward hooks, aligned with rollout steps, in bounded memory.

`RoutingRecorder` hooks every `SparseMoE` of a policy (`register_forward_hook`; the modeling code is not
touched) and reads the `RoutingDecision` each layer leaves in `last_routing`. The caller brackets each policy
call with `begin_step(contexts)` / `end_step(actions)`, one `StepContext` per batch element, so every
inference becomes a *routing record*: episode, step, progress, phase, robot state, predicted action, and per
layer the top-1 expert-token fraction v_r, the top-K usage and the mean router probabilities of its tokens.

Memory stays bounded on long runs:
- token-level counts (per layer, and per token role) are aggregated as they arrive;
- a record keeps only 3 x N floats per layer (v_r, top-K fraction, mean probability) plus its state/action;
- hidden states are kept only for a uniform random sample of tokens per layer (reservoir sampling).

With action chunking the model runs once per chunk, so `end_step` after a `select_action` served from the
action queue finds no routing and creates no record.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

from lerobot_meat.moe import RoutingDecision, SparseMoE
from lerobot_meat.routing.records import HiddenSample, LayerAggregate, RoutingRecords


@dataclass
class StepContext:
    """What the caller knows about one batch element of one policy call.

    Attributes:
        episode: Episode (rollout) id.
        step: Time step within the episode (env step or dataset frame index).
        progress: Rollout progress in [0, 1] (may be filled in later with `RoutingRecords.set_progress`).
        phase: Integer phase label, -1 when unknown.
        state: (Ds,) robot state, or None.
        reward: Reward / stage at this step, NaN when unknown.
        action: (Da,) predicted action; `end_step(actions)` sets it, a caller may set it later.
    """

    episode: int
    step: int
    progress: float = float("nan")
    phase: int = -1
    state: np.ndarray | None = None
    reward: float = float("nan")
    action: np.ndarray | None = None


def layer_name(module: SparseMoE) -> str:
    """A stable name for a MoE layer, e.g. "encoder.0" or "decoder.6"."""
    return f"{module.stack}.{module.layer_index}"


def token_roles(stack: str, seq_len: int, config) -> list[tuple[str, int]]:
    """(role, position) of each of a layer's S sequence positions, in ACT's token order.

    Encoder: latent, [robot state], [env state], then image feature pixels (position = pixel index over all
    cameras). Decoder: the action-chunk position. VAE encoder: cls, [robot state], then the action chunk.
    `config` is the policy's ACT/MEAT config (which optional state tokens exist). Positions of the named
    single tokens are 0.
    """
    has_state = bool(getattr(config, "robot_state_feature", None))
    has_env = bool(getattr(config, "env_state_feature", None))
    if stack == "decoder":
        return [("action", s) for s in range(seq_len)]
    if stack == "encoder":
        prefix = ["latent"] + ["state"] * has_state + ["env_state"] * has_env
        rest_role = "image"
    elif stack == "vae_encoder":
        prefix = ["cls"] + ["state"] * has_state
        rest_role = "action"
    else:
        return [("token", s) for s in range(seq_len)]
    prefix = prefix[:seq_len]
    roles = [(role, 0) for role in prefix]
    roles += [(rest_role, s) for s in range(seq_len - len(prefix))]
    return roles


class _Reservoir:
    """Algorithm-R reservoir sampling of token rows, vectorized per forward pass."""

    def __init__(self, capacity: int, rng: np.random.Generator):
        self.capacity = capacity
        self.rng = rng
        self.seen = 0
        self.columns: dict[str, np.ndarray] | None = None

    def offer(self, n_new: int, take) -> None:
        """Offer n_new tokens; `take(indices)` returns a dict of column arrays for those token indices."""
        if self.capacity <= 0 or n_new == 0:
            return
        global_pos = self.seen + np.arange(n_new)
        slots = np.where(global_pos < self.capacity, global_pos, self.rng.integers(0, global_pos + 1))
        accepted = np.flatnonzero(slots < self.capacity)
        # Within one batch a later token may replace an earlier one in the same slot: keep the last, which is
        # what one-at-a-time reservoir sampling would leave.
        accepted_slots = slots[accepted]
        _, last_from_end = np.unique(accepted_slots[::-1], return_index=True)
        keep = accepted[len(accepted) - 1 - last_from_end]
        self.seen += n_new
        if keep.size == 0:
            return
        values = take(keep)
        if self.columns is None:
            self.columns = {
                name: np.zeros((self.capacity, *value.shape[1:]), dtype=value.dtype)
                for name, value in values.items()
            }
        for name, value in values.items():
            self.columns[name][slots[keep]] = value

    def sample(self) -> dict[str, np.ndarray] | None:
        if self.columns is None:
            return None
        n = min(self.seen, self.capacity)
        return {name: column[:n] for name, column in self.columns.items()}


class RoutingRecorder:
    """Forward hooks on a policy's `SparseMoE` layers that record routing per layer, token and step.

    Use as a context manager (hooks are removed on exit, also after an exception):

        with RoutingRecorder(policy, hidden_samples=2000) as recorder:
            recorder.begin_step([StepContext(episode=0, step=t)])
            action = policy.select_action(batch)
            recorder.end_step(action)
        records = recorder.records()

    Args:
        policy: A MEAT policy (anything with `SparseMoE` submodules; its `config` names the state tokens).
        hidden_samples: Tokens per layer whose hidden state is kept (reservoir sample); 0 keeps none.
        seed: Seed of the reservoir sampling.
        phase_names: Names of the integer phase labels, stored with the records.
    """

    def __init__(
        self,
        policy: nn.Module,
        hidden_samples: int = 0,
        seed: int = 0,
        phase_names: Sequence[str] | None = None,
    ):
        self.modules = [m for m in policy.modules() if isinstance(m, SparseMoE)]
        if not self.modules:
            raise ValueError("the policy has no SparseMoE layer to record")
        self.config = getattr(policy, "config", None)
        self.layers = [layer_name(m) for m in self.modules]
        self.n_experts = self.modules[0].n_experts
        self.top_k = self.modules[0].top_k
        self.hidden_samples = hidden_samples
        self.phase_names = list(phase_names) if phase_names is not None else None
        rng = np.random.default_rng(seed)
        self.aggregates = {name: LayerAggregate(self.n_experts) for name in self.layers}
        self._reservoirs = {name: _Reservoir(hidden_samples, rng) for name in self.layers}
        self._roles_cache: dict[tuple[str, int], tuple] = {}
        self._handles: list = []
        # Records: metadata lists, and per layer lists of (record ids, (B, 3, N) arrays).
        self._meta: list[StepContext] = []
        # Episode id -> number of steps; sources set it so `records()` can fill in rollout progress.
        self.lengths: dict[int, int] | None = None
        self._per_layer: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {name: [] for name in self.layers}
        self._pending: list[StepContext] | None = None
        self._pending_layers: dict[str, np.ndarray] = {}

    # --- hooks -----------------------------------------------------------------------------------------
    def attach(self) -> "RoutingRecorder":
        if not self._handles:
            for module, name in zip(self.modules, self.layers, strict=True):
                self._handles.append(module.register_forward_hook(self._make_hook(name)))
        return self

    def detach(self) -> None:
        for handle in self._handles:
            handle.remove()
        self._handles = []

    def __enter__(self) -> "RoutingRecorder":
        return self.attach()

    def __exit__(self, *exc) -> None:
        self.detach()

    def _make_hook(self, name: str):
        def hook(module: SparseMoE, inputs: tuple[Tensor, ...], output) -> None:
            if module.last_routing is not None:
                self._observe(name, module.last_routing, inputs[0])

        return hook

    def _roles(self, stack: str, seq_len: int):
        """Per sequence position: role name (S,), position (S,), group id (S,), and the G group keys.

        Image pixels share one group ("image", -1) so the encoder has a handful of groups; every decoder
        position is its own group (the position in the action chunk matters there).
        """
        key = (stack, seq_len)
        if key not in self._roles_cache:
            roles = token_roles(stack, seq_len, self.config)
            names = np.array([r for r, _ in roles])
            positions = np.array([p for _, p in roles], dtype=np.int32)
            group_of = [(r, -1) if r == "image" else (r, p) for r, p in roles]
            group_keys = list(dict.fromkeys(group_of))
            groups = np.array([group_keys.index(g) for g in group_of], dtype=np.int64)
            self._roles_cache[key] = (names, positions, groups, group_keys)
        return self._roles_cache[key]

    @torch.no_grad()
    def _observe(self, name: str, decision: RoutingDecision, hidden_states: Tensor) -> None:
        """Fold one layer's RoutingDecision into the aggregates, the pending records and the reservoir.

        Args:
            hidden_states: (S, B, D) the layer's input, the token representations its router saw.
        """
        seq_len, batch_size = decision.sequence_shape
        n = self.n_experts
        # Check alignment before touching any state, so a misuse leaves the recorder as it was.
        if self._pending is not None:
            if len(self._pending) != batch_size:
                raise ValueError(
                    f"begin_step got {len(self._pending)} contexts, layer {name} saw a batch of {batch_size}"
                )
            if name in self._pending_layers:
                raise RuntimeError(f"layer {name} ran twice within one begin_step/end_step")
        indices = decision.expert_indices.detach().cpu().numpy().reshape(seq_len, batch_size, -1)  # (S,B,K)
        probs = decision.router_probs.detach().float().cpu().numpy().reshape(seq_len, batch_size, n)
        if decision.token_mask is None:
            real = np.ones((seq_len, batch_size), dtype=bool)
        else:
            real = decision.token_mask.detach().cpu().numpy().reshape(seq_len, batch_size)
        eye = np.eye(n, dtype=np.float64)
        topk_hot = eye[indices].sum(axis=2) * real[..., None]  # (S, B, N) count of slots per expert
        top1_hot = eye[indices[..., 0]] * real[..., None]  # (S, B, N)
        probs_real = probs * real[..., None]

        agg = self.aggregates[name]
        agg.topk_counts += topk_hot.sum(axis=(0, 1))
        agg.top1_counts += top1_hot.sum(axis=(0, 1))
        agg.prob_sum += probs_real.sum(axis=(0, 1))
        agg.n_tokens += int(real.sum())
        roles, positions, groups, group_keys = self._roles(decision.stack, seq_len)
        # Sum over batch, then over the sequence positions of each (role, position) group: (G, N).
        group_topk = np.zeros((len(group_keys), n))
        group_top1 = np.zeros((len(group_keys), n))
        group_tokens = np.zeros(len(group_keys))
        np.add.at(group_topk, groups, topk_hot.sum(axis=1))
        np.add.at(group_top1, groups, top1_hot.sum(axis=1))
        np.add.at(group_tokens, groups, real.sum(axis=1))
        for g, key in enumerate(group_keys):
            if key not in agg.role_tokens:
                agg.role_topk[key] = np.zeros(n)
                agg.role_top1[key] = np.zeros(n)
                agg.role_tokens[key] = 0
            agg.role_topk[key] += group_topk[g]
            agg.role_top1[key] += group_top1[g]
            agg.role_tokens[key] += int(group_tokens[g])

        # Per record (one per batch element): fractions over that element's real tokens.
        n_real = np.maximum(real.sum(axis=0), 1)[:, None]  # (B, 1)
        per_record = np.stack(
            [
                top1_hot.sum(axis=0) / n_real,
                topk_hot.sum(axis=0) / (n_real * self.top_k),
                probs_real.sum(axis=0) / n_real,
            ],
            axis=1,
        ).astype(np.float32)  # (B, 3, N)

        # Records are appended at end_step in batch order, so batch element b becomes record len(meta) + b.
        first_record = None
        if self._pending is not None:
            self._pending_layers[name] = per_record
            first_record = len(self._meta)

        reservoir = self._reservoirs[name]
        if reservoir.capacity > 0:
            token_s, token_b = np.nonzero(real)  # row-major over (S, B): token t = s * B + b
            hidden = hidden_states.detach().reshape(seq_len, batch_size, -1)

            def take(chosen: np.ndarray) -> dict[str, np.ndarray]:
                s, b = token_s[chosen], token_b[chosen]
                record = b + first_record if first_record is not None else np.full(len(b), -1)
                return {
                    "hidden": hidden[torch.from_numpy(s), torch.from_numpy(b)].float().cpu().numpy(),
                    "top1": indices[s, b, 0].astype(np.int16),
                    "topk": indices[s, b].astype(np.int16),
                    "record": record.astype(np.int64),
                    "role": roles[s],
                    "position": positions[s],
                }

            reservoir.offer(len(token_s), take)

    # --- step alignment --------------------------------------------------------------------------------
    def begin_step(self, contexts: Sequence[StepContext]) -> None:
        """Announce the next policy call: one context per batch element."""
        if self._pending is not None:
            raise RuntimeError("begin_step called twice without end_step")
        self._pending = list(contexts)
        self._pending_layers = {}

    def end_step(self, predicted_actions=None) -> bool:
        """Close the policy call; returns whether the model ran (a record was made per batch element).

        Args:
            predicted_actions: (B, A) actions the policy returned for this call, or None.
        """
        if self._pending is None:
            raise RuntimeError("end_step called without begin_step")
        contexts, layers = self._pending, self._pending_layers
        self._pending, self._pending_layers = None, {}
        if not layers:
            return False
        ids = np.arange(len(self._meta), len(self._meta) + len(contexts))
        actions = None
        if predicted_actions is not None:
            actions = np.asarray(
                predicted_actions.detach().cpu() if torch.is_tensor(predicted_actions) else predicted_actions,
                dtype=np.float32,
            ).reshape(len(contexts), -1)
        for b, context in enumerate(contexts):
            if actions is not None:
                context.action = actions[b]
            self._meta.append(context)
        for name, per_record in layers.items():
            self._per_layer[name].append((ids, per_record))
        return True

    # --- results ---------------------------------------------------------------------------------------
    def records(self) -> RoutingRecords:
        """Stack what was recorded so far into a `RoutingRecords`."""
        n_rec, n_layers, n = len(self._meta), len(self.layers), self.n_experts
        fractions = np.full((n_rec, n_layers, 3, n), np.nan, dtype=np.float32)
        for li, name in enumerate(self.layers):
            for ids, per_record in self._per_layer[name]:
                fractions[ids, li] = per_record
        # A layer that never ran (the VAE encoder at inference) is not reported.
        ran = [
            li
            for li, name in enumerate(self.layers)
            if self._per_layer[name] or self.aggregates[name].n_tokens
        ]
        layers = [self.layers[li] for li in ran]
        fractions = fractions[:, ran]

        def stack_optional(values: list) -> np.ndarray | None:
            if not values or any(v is None for v in values):
                return None
            return np.stack([np.asarray(v, dtype=np.float32).ravel() for v in values])

        hidden = {}
        for name in layers:
            sample = self._reservoirs[name].sample()
            if sample is not None:
                hidden[name] = HiddenSample(**sample)
        records = RoutingRecords(
            layers=layers,
            n_experts=n,
            top_k=self.top_k,
            aggregates={name: self.aggregates[name] for name in layers},
            episode=np.array([m.episode for m in self._meta], dtype=np.int64),
            step=np.array([m.step for m in self._meta], dtype=np.int64),
            progress=np.array([m.progress for m in self._meta], dtype=np.float64),
            phase=np.array([m.phase for m in self._meta], dtype=np.int64),
            reward=np.array([m.reward for m in self._meta], dtype=np.float64),
            state=stack_optional([m.state for m in self._meta]),
            action=stack_optional([m.action for m in self._meta]),
            top1_fraction=fractions[:, :, 0],
            topk_fraction=fractions[:, :, 1],
            mean_prob=fractions[:, :, 2],
            hidden=hidden,
            phase_names=self.phase_names,
            lengths=self.lengths,
        )
        if np.isnan(records.progress).any():
            # Progress the caller did not give: step / (episode length - 1).
            given = records.progress.copy()
            records.set_progress_from_lengths(self.lengths)
            records.progress = np.where(np.isnan(given), records.progress, given)
        return records
