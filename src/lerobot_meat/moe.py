"""The sparse Mixture-of-Experts feed-forward layer that MEAT puts into ACT's transformer blocks.

Routing (paper section 3.3, eq. 6-9), per token x:

    probs   = softmax(x @ W_R)                       (N,)
    chosen  = top-K of (probs + expert_bias)         the bias only picks experts (aux-free balancing)
    gates   = probs[chosen] / sum(probs[chosen])     renormalized, unbiased
    y       = sum_k gates[k] * expert_{chosen[k]}(x)  (+ shared_expert(x) when n_shared_experts = 1)

The layer is dropless (no capacity limit). How the tokens reach their experts (the dispatch) does not change
the result, only its cost and whether the host must read device data:

- "sorted": the (token, slot) pairs sorted by expert and split per expert; each expert runs only on its own
  tokens (the routed FLOPs), but the split sizes are read back to the host once per layer.
- "dense": every expert runs on every token and is weighted by a (T, N) gate matrix that is zero off the
  top-K: N/K times the routed FLOPs, static shapes, no host read.
- "grouped": the sorted pairs through torch's grouped matmul (`torch._grouped_mm`), with per-expert offsets
  that stay on the device: the routed FLOPs, static shapes, no host read, but the expert weights are stacked
  into one tensor at every call.
- "padded": tokens scattered into an (N, capacity=T, D) buffer, one batched matmul over stacked expert
  weights: static shapes, no host read, the FLOPs of "dense" plus the scatter and the weight stacking.

"auto" (the default) picks "sorted" for eager CPU, where reading the counts costs no device sync, and "dense"
whenever the forward is traced (torch.compile, torch.export) or runs on another device; the measurements
behind that rule are in docs/benchmarks.md.
"""

import contextlib
from dataclasses import dataclass, field
from typing import Literal

import torch
import torch.distributed as dist
from torch import Tensor, nn

Dispatch = Literal["auto", "sorted", "dense", "grouped", "padded"]
DISPATCHES: tuple[str, ...] = ("sorted", "dense", "grouped", "padded")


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
    # Memo of the derived tensors; a plain dict rather than functools.cached_property, whose lock (Python
    # 3.11) torch.compile cannot trace.
    _derived: dict[str, Tensor] = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_experts(self) -> int:
        return self.router_probs.shape[-1]

    @property
    def real_token_weights(self) -> Tensor:
        """(T,) router_probs.dtype: 1 for real tokens, 0 for padded ones.

        Padding is weighted out rather than selected away: boolean indexing has a data-dependent shape and
        would make the host wait for the device in every MoE layer of every training step.
        """
        if "real_token_weights" not in self._derived:
            if self.token_mask is None:
                weights = torch.ones_like(self.router_probs[:, 0])
            else:
                weights = self.token_mask.to(self.router_probs.dtype)
            self._derived["real_token_weights"] = weights
        return self._derived["real_token_weights"]

    @property
    def tokens_per_expert(self) -> Tensor:
        """(N,) float: how many real tokens have each expert among their top-K."""
        if "tokens_per_expert" not in self._derived:
            self._derived["tokens_per_expert"] = self._count_tokens_per_expert()
        return self._derived["tokens_per_expert"]

    def _count_tokens_per_expert(self) -> Tensor:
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
        # (N,) top-K counts of the last training forward, written in place so that a traced forward
        # (torch.compile, torch.export) only mutates a buffer; all zeros (no forward since the last update)
        # makes the sign in `update_expert_bias` zero, so no host check is needed. Not saved.
        self.register_buffer("load_since_update", torch.zeros(len(experts)), persistent=False)
        # Set by the policy for the duration of a forward: (B, P) True where the last P tokens are padding.
        self.trailing_pad_mask: Tensor | None = None
        self.last_routing: RoutingDecision | None = None
        self.dispatch: Dispatch = "auto"

    def _apply(self, fn, recurse: bool = True):
        """`.to(torch.bfloat16)` / `.half()` cast everything but the routing: the router weight, the bias and
        the load stay fp32, because a bias step of 1e-3 vanishes in bf16 next to a bias of order 1, and
        a half-precision router flips near-tied top-K choices."""
        super()._apply(fn, recurse)
        for owner, name in ((self.router, "weight"), (self, "expert_bias"), (self, "load_since_update")):
            tensor = getattr(owner, name)
            if tensor.is_floating_point() and tensor.dtype != torch.float32:
                if isinstance(tensor, nn.Parameter):
                    tensor.data = tensor.data.float()
                else:
                    owner._buffers[name] = tensor.float()
        return self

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

    def resolved_dispatch(self, tokens: Tensor) -> str:
        """The dispatch "auto" stands for, for these (T, D) tokens (see the module docstring)."""
        if self.dispatch != "auto":
            return self.dispatch
        if tokens.device.type == "cpu" and not torch.compiler.is_compiling():
            return "sorted"
        return "dense"

    def forward(self, x: Tensor) -> Tensor:
        """x: (S, B, D) -> (S, B, D)."""
        seq_len, batch_size, dim = x.shape
        tokens = x.reshape(-1, dim)  # (T, D)

        # The router runs in fp32 even under autocast: its logits decide discrete top-K choices.
        device_type = tokens.device.type
        # Meta tensors (shape checks) have no autocast; the availability query would break a traced graph.
        no_autocast = (
            contextlib.nullcontext() if device_type == "meta" else torch.autocast(device_type, enabled=False)
        )
        with no_autocast:
            # Through the module (not F.linear on its weight), so that per-module FLOP counts see the router.
            logits = self.router(tokens.float())  # `_apply` keeps its weight fp32
        router_probs = logits.softmax(dim=-1)  # (T, N) fp32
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
        dispatch = self.resolved_dispatch(tokens)
        if dispatch == "sorted":
            self._dispatch_sorted(tokens, expert_indices, gate_weights, out)
        elif dispatch == "dense":
            self._dispatch_dense(tokens, expert_indices, gate_weights, out)
        elif dispatch == "grouped":
            self._dispatch_grouped(tokens, expert_indices, gate_weights, out)
        elif dispatch == "padded":
            self._dispatch_padded(tokens, expert_indices, gate_weights, out)
        else:
            raise ValueError(f"dispatch must be 'auto' or one of {DISPATCHES}, got {dispatch!r}")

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
            self.load_since_update.copy_(self.last_routing.tokens_per_expert.detach())
        return out.view(seq_len, batch_size, dim)

    def _dispatch_sorted(
        self, tokens: Tensor, expert_indices: Tensor, gate_weights: Tensor, out: Tensor
    ) -> None:
        """Adds sum_k gate * expert(token) into out (T, D), each expert on its own tokens; one host read."""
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

    def _dispatch_dense(
        self, tokens: Tensor, expert_indices: Tensor, gate_weights: Tensor, out: Tensor
    ) -> None:
        """Adds sum_n combine[:, n] * expert_n(tokens) into out (T, D), combine (T, N) zero off the top-K."""
        combine = torch.zeros(
            tokens.shape[0], self.n_experts, dtype=gate_weights.dtype, device=gate_weights.device
        ).scatter(1, expert_indices, gate_weights)
        for index, expert in enumerate(self.experts):
            out.add_((expert(tokens) * combine[:, index, None]).to(out.dtype))

    def _dispatch_grouped(
        self, tokens: Tensor, expert_indices: Tensor, gate_weights: Tensor, out: Tensor
    ) -> None:
        """Adds sum_k gate * expert(token) into out (T, D) with two grouped matmuls over the sorted pairs.

        Assumes `FeedForward` experts sharing one activation, and feature sizes whose fp32 rows are a multiple
        of 16 bytes (the kernel's stride rule; D and F multiples of 4).
        """
        chosen = expert_indices.flatten()  # (T*K,)
        order = chosen.argsort(stable=True)
        token_ids = order // self.top_k  # (T*K,) grouped by expert
        counts = torch.zeros(self.n_experts, dtype=torch.long, device=chosen.device)
        counts.index_add_(0, chosen, torch.ones_like(chosen))
        # The group ends stay a device tensor: the kernel reads them, the host never does.
        offsets = counts.cumsum(0).to(torch.int32)  # (N,)
        expert_of_row = chosen.index_select(0, order)  # (T*K,)
        first = self.experts[0]
        hidden = _grouped_linear(
            tokens.index_select(0, token_ids), [e.linear1 for e in self.experts], offsets, expert_of_row
        )
        hidden = first.dropout(first.activation(hidden))
        routed = _grouped_linear(hidden, [e.linear2 for e in self.experts], offsets, expert_of_row)
        weighted = routed * gate_weights.flatten().index_select(0, order)[:, None]  # (T*K, D)
        out.index_add_(0, token_ids, weighted.to(out.dtype))

    def _dispatch_padded(
        self, tokens: Tensor, expert_indices: Tensor, gate_weights: Tensor, out: Tensor
    ) -> None:
        """Adds the routed outputs into out (T, D) through an (N, T, D) buffer and batched matmuls.

        Capacity T is dropless: a token picks an expert at most once. Assumes the experts are `FeedForward`s
        sharing one activation (MEAT builds them so).
        """
        n_tokens, dim = tokens.shape
        chosen = expert_indices.flatten()  # (T*K,)
        # Each pair's rank among the pairs of its expert, by a cumulative sum over a one-hot (T*K, N) (not
        # F.one_hot, which checks the index range on the host).
        one_hot = torch.zeros(chosen.shape[0], self.n_experts, dtype=torch.long, device=chosen.device)
        one_hot.scatter_(1, chosen[:, None], 1)
        rank = (one_hot.cumsum(0) - 1).gather(1, chosen[:, None]).squeeze(1)
        slot = chosen * n_tokens + rank  # (T*K,) distinct rows of the (N*T, D) buffer
        token_ids = torch.arange(n_tokens, device=tokens.device).repeat_interleave(self.top_k)  # (T*K,)
        buffer = tokens.new_zeros(self.n_experts * n_tokens, dim).index_copy(0, slot, tokens[token_ids])
        hidden = _stacked_linear(
            buffer.view(self.n_experts, n_tokens, dim), [e.linear1 for e in self.experts]
        )
        first = self.experts[0]
        hidden = first.dropout(first.activation(hidden))
        routed = _stacked_linear(hidden, [e.linear2 for e in self.experts]).reshape(-1, dim)  # (N*T, D)
        weighted = routed.index_select(0, slot) * gate_weights.flatten()[:, None]  # (T*K, D)
        out.index_add_(0, token_ids, weighted.to(out.dtype))

    @torch.no_grad()
    def update_expert_bias(self, rate: float) -> None:
        """Aux-free balancing step b_i += rate * sign(mean load - load_i), from the last training forward.

        Loads are summed over processes first, so every DDP rank applies the same update. Without a training
        forward since the last update the load is all zeros and the step is zero.
        """
        load = self.load_since_update.clone()
        if dist.is_available() and dist.is_initialized():
            dist.all_reduce(load)
        self.expert_bias += rate * torch.sign(load.mean() - load)
        self.load_since_update.zero_()


def _plain_linears(linears: list[nn.Linear], dispatch: str) -> list[nn.Linear]:
    """The linears, if their weights are all they compute; an adapter (PEFT's LoRA wraps each expert's
    linears) would be skipped by a dispatch that reads the weights, so it is refused by name."""
    for linear in linears:
        if type(linear) is not nn.Linear:
            raise ValueError(
                f"dispatch {dispatch!r} reads the experts' weights and would skip their "
                f"{type(linear).__name__} wrapper (e.g. a LoRA adapter): use dispatch 'auto', 'sorted' or "
                "'dense', which call the experts"
            )
    return linears


def _stacked_linear(x: Tensor, linears: list[nn.Linear]) -> Tensor:
    """x (N, C, in) through N linears, expert n on x[n]: one batched matmul, (N, C, in) -> (N, C, out)."""
    linears = _plain_linears(linears, "padded")
    weight = torch.stack([linear.weight for linear in linears]).transpose(1, 2)  # (N, in, out)
    if linears[0].bias is None:
        return torch.bmm(x, weight)
    bias = torch.stack([linear.bias for linear in linears])[:, None]  # (N, 1, out)
    return torch.baddbmm(bias, x, weight)


def _grouped_linear(x: Tensor, linears: list[nn.Linear], offsets: Tensor, expert_of_row: Tensor) -> Tensor:
    """Rows of x (R, in) grouped by expert (group n ends at offsets[n]), each through its linear: (R, out)."""
    linears = _plain_linears(linears, "grouped")
    weight = torch.stack([linear.weight for linear in linears]).transpose(1, 2)  # (N, in, out)
    # The weights take the rows' dtype: under autocast the rows may already be half precision.
    y = torch._grouped_mm(x, weight.to(x.dtype), offs=offsets)
    if linears[0].bias is None:
        return y
    return y + torch.stack([linear.bias for linear in linears]).to(y.dtype).index_select(0, expert_of_row)
