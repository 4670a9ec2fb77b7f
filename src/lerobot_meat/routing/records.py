"""What a `RoutingRecorder` hands back: routing records aligned with rollout steps (`RoutingRecords`), each
layer's running token counts (`LayerAggregate`) and its sample of hidden states (`HiddenSample`).

Plain numpy: the analysis, tables and figures read these without torch or a policy.
"""

from dataclasses import dataclass, field

import numpy as np

STACK_SHORT_NAMES = {"encoder": "Enc.", "decoder": "Dec.", "vae_encoder": "VAE"}


def short_layer_name(name: str) -> str:
    """Tables 6/7's spelling of a layer name: "decoder.6" -> "Dec. 6"."""
    stack, _, index = name.rpartition(".")
    return f"{STACK_SHORT_NAMES.get(stack, stack)} {index}"


@dataclass
class HiddenSample:
    """A uniform random sample of one layer's tokens with their hidden states (for Fig. 10).

    Attributes (M = sampled tokens):
        hidden: (M, D) float32 hidden states entering the router.
        top1: (M,) int16 top-1 (first selected) expert.
        topk: (M, K) int16 selected experts.
        record: (M,) int64 record id (-1 for a forward outside `begin_step`/`end_step`).
        role: (M,) role name per token.
        position: (M,) int32 position within the role (chunk position in the decoder).
    """

    hidden: np.ndarray
    top1: np.ndarray
    topk: np.ndarray
    record: np.ndarray
    role: np.ndarray
    position: np.ndarray


@dataclass
class LayerAggregate:
    """Running token-level counts of one layer.

    Attributes:
        topk_counts: (N,) how often each expert was among a token's top-K (eq. 12's numerator).
        top1_counts: (N,) how often each expert was a token's top-1.
        prob_sum: (N,) sum of router probabilities over tokens.
        n_tokens: real tokens seen.
        role_topk / role_top1 / role_tokens: the same per (role, position) key; all image pixels share the
            key ("image", -1), decoder tokens are keyed by their action-chunk position.
    """

    n_experts: int
    topk_counts: np.ndarray = None
    top1_counts: np.ndarray = None
    prob_sum: np.ndarray = None
    n_tokens: int = 0
    role_topk: dict = field(default_factory=dict)
    role_top1: dict = field(default_factory=dict)
    role_tokens: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in ("topk_counts", "top1_counts", "prob_sum"):
            if getattr(self, name) is None:
                setattr(self, name, np.zeros(self.n_experts, dtype=np.float64))


@dataclass
class RoutingRecords:
    """Everything a `RoutingRecorder` collected (R records, L layers, N experts).

    Attributes:
        layers: L layer names ("encoder.0", ...), in the policy's module order.
        n_experts, top_k: N and K.
        aggregates: layer name -> LayerAggregate (token-level counts over every recorded forward).
        episode, step: (R,) int64.
        progress: (R,) float64 in [0, 1].
        phase: (R,) int64, -1 unknown.
        reward: (R,) float64.
        state: (R, Ds) float32 or None; action: (R, Da) float32 or None.
        top1_fraction: (R, L, N) float32 v_r per layer (NaN where a layer did not run for that record).
        topk_fraction: (R, L, N) float32 top-K usage of the record's tokens.
        mean_prob: (R, L, N) float32 mean router probability of the record's tokens (Fig. 6).
        hidden: layer name -> HiddenSample (empty when hidden states were not sampled).
        phase_names: names of phase labels 0..P-1, or None.
        lengths: episode id -> number of steps of the episode, when the source knows it.
    """

    layers: list[str]
    n_experts: int
    top_k: int
    aggregates: dict[str, LayerAggregate]
    episode: np.ndarray
    step: np.ndarray
    progress: np.ndarray
    phase: np.ndarray
    reward: np.ndarray
    state: np.ndarray | None
    action: np.ndarray | None
    top1_fraction: np.ndarray
    topk_fraction: np.ndarray
    mean_prob: np.ndarray
    hidden: dict[str, HiddenSample]
    phase_names: list[str] | None = None
    lengths: dict[int, int] | None = None

    @property
    def n_records(self) -> int:
        return len(self.episode)

    def layer_index(self, name: str) -> int:
        return self.layers.index(name)

    def set_progress_from_lengths(self, lengths: dict[int, int] | None = None) -> None:
        """Fill progress = step / (episode length - 1) for every record.

        Args:
            lengths: episode id -> number of steps of that episode; by default the last recorded step + 1.
        """
        progress = np.zeros(self.n_records)
        for ep in np.unique(self.episode):
            rows = self.episode == ep
            last = self.step[rows].max() if lengths is None else lengths[int(ep)] - 1
            progress[rows] = self.step[rows] / max(last, 1)
        self.progress = progress

    def select(self, keep: np.ndarray) -> "RoutingRecords":
        """A copy with only the records `keep` selects: an (R,) bool mask or record indices, in that order.

        Aggregates and hidden samples are shared, not filtered (hidden samples refer to the original record
        ids).
        """
        keep = np.asarray(keep)
        return RoutingRecords(
            layers=self.layers,
            n_experts=self.n_experts,
            top_k=self.top_k,
            aggregates=self.aggregates,
            episode=self.episode[keep],
            step=self.step[keep],
            progress=self.progress[keep],
            phase=self.phase[keep],
            reward=self.reward[keep],
            state=None if self.state is None else self.state[keep],
            action=None if self.action is None else self.action[keep],
            top1_fraction=self.top1_fraction[keep],
            topk_fraction=self.topk_fraction[keep],
            mean_prob=self.mean_prob[keep],
            hidden=self.hidden,
            phase_names=self.phase_names,
            lengths=self.lengths,
        )
