"""The sparse Mixture-of-Experts feed-forward layer that MEAT puts into ACT's transformer blocks.

Routing (paper section 3.3, eq. 6-9), per token x:

    probs   = softmax(x @ W_R)                       (N,)
    chosen  = top-K of (probs + expert_bias)         the bias only picks experts (aux-free balancing)
    gates   = probs[chosen] / sum(probs[chosen])     renormalized, unbiased
    y       = sum_k gates[k] * expert_{chosen[k]}(x)  (+ shared_expert(x) when n_shared_experts = 1)

The layer is dropless (no capacity limit) and runs each expert only on the tokens routed to it.
"""

from dataclasses import dataclass
from functools import cached_property

import torch
import torch.distributed as dist
from torch import Tensor, nn


@dataclass
class RoutingDecision:
    """What one MoE layer decided in its last forward pass.

    Tokens are the layer's (S, B) input sequence flattened in row-major order: token t = s * B + b, so
    `tensor.view(S, B, ...)` recovers the sequence layout. In the encoder, s indexes ACT's token order
    (latent, [robot state], [env state], image feature pixels); in the decoder, s is the position in the
    action chunk; in the VAE encoder, s indexes (cls, [robot state], action chunk).

    Attributes:
        stack: "vae_encoder", "encoder" or "decoder".
        layer_index: Index of the transformer layer within its stack.
        sequence_shape: (S, B) of the layer's input.
        router_probs: (T, N) softmax router probabilities (part of the autograd graph when training).
        expert_indices: (T, K) selected experts per token, highest biased score first.
        gate_weights: (T, K) renormalized router probabilities of the selected experts.
        token_mask: (T,) True for real tokens, False for padded action positions; None means all are real.
    """

    stack: str
    layer_index: int
    sequence_shape: tuple[int, int]
    router_probs: Tensor
    expert_indices: Tensor
    gate_weights: Tensor
    token_mask: Tensor | None = None

    @property
    def n_experts(self) -> int:
        return self.router_probs.shape[-1]

    @cached_property
    def real_token_weights(self) -> Tensor:
        """(T,) router_probs.dtype: 1 for real tokens, 0 for padded ones.

        Padding is weighted out rather than selected away: boolean indexing has a data-dependent shape and
        would make the host wait for the device in every MoE layer of every training step.
        """
        if self.token_mask is None:
            return torch.ones_like(self.router_probs[:, 0])
        return self.token_mask.to(self.router_probs.dtype)

    @cached_property
    def tokens_per_expert(self) -> Tensor:
        """(N,) float: how many real tokens have each expert among their top-K."""
        top_k = self.expert_indices.shape[-1]
        # float32 whatever the probabilities' dtype, so the counts stay exact up to 2^24 tokens.
        counts = torch.zeros(self.n_experts, dtype=torch.float32, device=self.router_probs.device)
        # expert_indices.flatten()[t * K + k] belongs to token t, hence repeat_interleave.
        return counts.index_add_(
            0, self.expert_indices.flatten(), self.real_token_weights.float().repeat_interleave(top_k)
        )

    def load_balancing_loss(self) -> Tensor:
        """Switch-style load-balancing loss N * sum_n f_n * p_n over the real tokens (paper eq. 6-8).

        f_n is the fraction of tokens whose top-K contains expert n (so sum_n f_n = K) and p_n the mean router
        probability of expert n. A perfectly uniform router (p_n = 1/N, f_n = K/N) gives exactly K. K is not a
        lower bound (f_n counts top-K picks, p_n averages probabilities), but routing that piles onto a few
        experts with confident probabilities drives it well above K.
        """
        real = self.real_token_weights
        n_tokens = real.sum().clamp(min=1)
        fraction_routed = self.tokens_per_expert / n_tokens
        # An elementwise product, not `real @ probs`: autocast would run the matmul in half precision.
        mean_prob = (self.router_probs * real[:, None]).sum(0) / n_tokens  # (N,)
        return self.n_experts * (fraction_routed * mean_prob).sum()


class FeedForward(nn.Module):
    """ACT's feed-forward block linear2(dropout(activation(linear1(x)))), (..., D) -> (..., D)."""

    def __init__(self, linear1: nn.Linear, activation, dropout: nn.Module, linear2: nn.Linear):
        super().__init__()
        self.linear1 = linear1
        self.activation = activation
        self.dropout = dropout
        self.linear2 = linear2

    @classmethod
    def new(cls, dim_model: int, dim_feedforward: int, dropout: float, activation) -> "FeedForward":
        return cls(
            nn.Linear(dim_model, dim_feedforward),
            activation,
            nn.Dropout(dropout),
            nn.Linear(dim_feedforward, dim_model),
        )

    def forward(self, x: Tensor) -> Tensor:
        return self.linear2(self.dropout(self.activation(self.linear1(x))))


class SparseMoE(nn.Module):
    """Top-K routed experts (+ an optional always-on shared expert), (S, B, D) -> (S, B, D).

    After each forward, `last_routing` holds the `RoutingDecision`, so routing statistics can be collected
    with `register_forward_hook` on this module without touching the modeling code (the hook receives the
    hidden states as its `inputs`; the decision keeps no copy of them).
    """

    def __init__(
        self,
        experts: list[FeedForward],
        dim_model: int,
        top_k: int,
        shared_expert: FeedForward | None = None,
        stack: str = "",
        layer_index: int = 0,
    ):
        super().__init__()
        if not 1 <= top_k <= len(experts):
            raise ValueError(f"top_k must be in [1, {len(experts)}], got {top_k}")
        self.router = nn.Linear(dim_model, len(experts), bias=False)  # W_R (D x N)
        self.experts = nn.ModuleList(experts)
        self.shared_expert = shared_expert
        self.top_k = top_k
        self.stack = stack
        self.layer_index = layer_index
        # Aux-free balancing bias (DeepSeek): saved with the weights, changed only by `update_expert_bias`.
        self.register_buffer("expert_bias", torch.zeros(len(experts)))
        # Set by the policy for the duration of a forward: (B, P) True where the last P tokens are padding.
        self.trailing_pad_mask: Tensor | None = None
        self.last_routing: RoutingDecision | None = None
        self._load_since_update: Tensor | None = None

    @property
    def n_experts(self) -> int:
        return len(self.experts)

    def _token_mask(self, seq_len: int, batch_size: int) -> Tensor | None:
        if self.trailing_pad_mask is None:
            return None
        is_real = torch.ones(seq_len, batch_size, dtype=torch.bool, device=self.trailing_pad_mask.device)
        n_padded = self.trailing_pad_mask.shape[1]
        is_real[seq_len - n_padded :] = ~self.trailing_pad_mask.T
        return is_real.flatten()

    def forward(self, x: Tensor) -> Tensor:
        """x: (S, B, D) -> (S, B, D)."""
        seq_len, batch_size, dim = x.shape
        tokens = x.reshape(-1, dim)  # (T, D)

        router_probs = self.router(tokens).softmax(dim=-1, dtype=torch.float32)  # (T, N)
        _, expert_indices = torch.topk(router_probs + self.expert_bias, self.top_k, dim=-1)  # (T, K)
        gate_weights = router_probs.gather(-1, expert_indices)
        gate_weights = gate_weights / gate_weights.sum(dim=-1, keepdim=True)  # (T, K)

        # The shared expert sees every token, so its output is the buffer the routed experts add into (no
        # zero-filled buffer, no extra (T, D) add); in-place adds are fine, addmm does not save its output.
        # `.to` keeps the accumulator in the input dtype under autocast (a no-op otherwise).
        if self.shared_expert is not None:
            out = self.shared_expert(tokens).to(tokens.dtype)
        else:
            out = torch.zeros_like(tokens)
        # Group the T*K (token, slot) pairs by expert with one stable sort, instead of one boolean scan and
        # one host sync (nonzero) per expert: order[i] = t * K + k, sorted by chosen expert.
        chosen = expert_indices.flatten()  # (T*K,)
        order = chosen.argsort(stable=True)
        # Counted with index_add_ rather than bincount, which on CUDA reads its input's max back to the host:
        # the split sizes are then this layer's only host sync.
        counts = torch.zeros(self.n_experts, dtype=torch.long, device=chosen.device)
        tokens_per_expert = counts.index_add_(0, chosen, torch.ones_like(chosen)).tolist()
        token_ids_per_expert = (order // self.top_k).split(tokens_per_expert)  # (T_e,) each
        gates_per_expert = gate_weights.flatten()[order].split(tokens_per_expert)  # (T_e,) each
        for expert, token_ids, gates in zip(
            self.experts, token_ids_per_expert, gates_per_expert, strict=True
        ):
            # Also runs with no token: the empty matmul keeps this expert in the autograd graph (zero grads),
            # so DDP never finds an unused parameter.
            weighted = expert(tokens.index_select(0, token_ids)) * gates[:, None]  # (T_e, D)
            out.index_add_(0, token_ids, weighted.to(out.dtype))

        self.last_routing = RoutingDecision(
            stack=self.stack,
            layer_index=self.layer_index,
            sequence_shape=(seq_len, batch_size),
            router_probs=router_probs,
            expert_indices=expert_indices,
            gate_weights=gate_weights,
            token_mask=self._token_mask(seq_len, batch_size),
        )
        if self.training:
            self._load_since_update = self.last_routing.tokens_per_expert.detach()
        return out.view(seq_len, batch_size, dim)

    @torch.no_grad()
    def update_expert_bias(self, rate: float) -> None:
        """Aux-free balancing step b_i += rate * sign(mean load - load_i), from the last training forward.

        Loads are summed over processes first, so every DDP rank applies the same update.
        """
        load = self._load_since_update
        if load is None:
            return
        if dist.is_available() and dist.is_initialized():
            load = load.clone()
            dist.all_reduce(load)
        self.expert_bias += rate * torch.sign(load.mean() - load)
        self._load_since_update = None
