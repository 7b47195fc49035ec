"""PPO update with fewer host synchronizations: rsl-rl-lib 5.x's PPO algorithm, one mini-batch step per CUDA graph.

rsl-rl's ``PPO.update`` reads three losses back to the host (``.item()``) and tests the KL divergence in Python in
every mini-batch, and launches a few hundred small kernels per mini-batch from Python. :class:`FastPPO` runs the same
algorithm — the same shuffled mini-batches (one ``randperm`` per update), clipped surrogate, clipped value loss,
entropy bonus, KL-adaptive learning rate, per-network gradient-norm clipping, Adam, observation-normalizer update —
with the losses summed on the device (one read per update) and, on a GPU, each mini-batch step replayed from a CUDA
graph: the adaptive learning rate then lives on the device (float64, the same arithmetic as rsl-rl's Python floats)
and Adam runs in its capturable form (the same update; float rounding differs in the last bits).

Without CUDA (or with RND, symmetry, recurrent models, multi-GPU or per-mini-batch advantage normalization), the
eager path runs: identical to rsl-rl's update except that the logged loss means are summed in float32 on the device.
Checkpoints stay rsl-rl's: :meth:`FastPPO.save` writes the optimizer in its ordinary (non-capturable) form.
Use :func:`use_fast_ppo` on a runner after construction (and after ``runner.load``; loading is also handled).
"""

from __future__ import annotations

import gc

import torch
import torch.nn as nn
from rsl_rl.algorithms import PPO

LOSS_KEYS = ("value", "surrogate", "entropy")


def adaptive_learning_rate(lr: torch.Tensor, kl_mean: torch.Tensor, desired_kl: float) -> torch.Tensor:
    """rsl-rl's KL-adaptive learning rate as tensor arithmetic: ÷1.5 (floor 1e-5) when the mean KL exceeds twice the
    target, ×1.5 (cap 1e-2) when it is positive and below half of it, else unchanged. ``lr`` is a float64 tensor so
    the steps match rsl-rl's Python-float arithmetic bit for bit."""
    down = kl_mean > desired_kl * 2.0
    up = (kl_mean < desired_kl / 2.0) & (kl_mean > 0.0)
    return torch.where(down, torch.clamp(lr / 1.5, min=1e-5), torch.where(up, torch.clamp(lr * 1.5, max=1e-2), lr))


class FastPPO(PPO):
    """rsl-rl PPO whose ``update`` syncs with the host once per update (see the module docstring)."""

    use_cuda_graph: bool = True

    # ------------------------------------------------------------------ set-up
    def _fast_init(self, use_cuda_graph: bool) -> None:
        self.use_cuda_graph = use_cuda_graph
        self._graph = None
        self._graph_key = None
        self.last_update_mode = None

    def _graph_supported(self) -> bool:
        return (self.use_cuda_graph and torch.device(self.device).type == "cuda" and not self.is_multi_gpu
                and self.rnd is None and self.symmetry is None and not self.actor.is_recurrent
                and not self.critic.is_recurrent and not self.normalize_advantage_per_mini_batch)

    def _eager_supported(self) -> bool:
        return self.rnd is None and self.symmetry is None and not self.actor.is_recurrent \
            and not self.critic.is_recurrent

    # ------------------------------------------------------------------ mini-batch step (shared by both paths)
    def _minibatch_step(self, data: dict, idx: torch.Tensor, loss_sums: torch.Tensor, lr_device: torch.Tensor | None,
                        grads_zeroed_outside: bool) -> None:
        """One PPO mini-batch step on the samples ``idx`` of the flattened rollout ``data`` (rsl-rl ``PPO.update``'s
        loop body). ``lr_device``: the float64 learning rate on the device (graph path), else None (Python float)."""
        obs = {k: v[idx] for k, v in data["obs"].items()}
        actions = data["actions"][idx]
        old_values = data["values"][idx]
        advantages = data["advantages"][idx]
        returns = data["returns"][idx]
        old_log_prob = data["log_prob"][idx]
        old_params = tuple(p[idx] for p in data["dist"])
        if self.normalize_advantage_per_mini_batch:
            with torch.no_grad():
                advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        # no autocast weight cache: cached casts would not be redone in a replayed CUDA graph
        with torch.amp.autocast(device_type=torch.device(self.device).type, enabled=self.use_mixed_precision,
                                dtype=torch.bfloat16, cache_enabled=False):
            self.actor(obs, stochastic_output=True)
            actions_log_prob = self.actor.get_output_log_prob(actions)
            values = self.critic(obs)
            distribution_params = self.actor.output_distribution_params
            entropy = self.actor.output_entropy
            if self.desired_kl is not None and self.schedule == "adaptive":
                with torch.no_grad():
                    kl_mean = torch.mean(self.actor.get_kl_divergence(old_params, distribution_params))
                    if lr_device is not None:
                        lr_device.copy_(adaptive_learning_rate(lr_device, kl_mean, self.desired_kl))
                        self._adam_lr.copy_(lr_device)
                    else:  # rsl-rl's host-side rule (one synchronization per mini-batch)
                        if kl_mean > self.desired_kl * 2.0:
                            self.learning_rate = max(1e-5, self.learning_rate / 1.5)
                        elif kl_mean < self.desired_kl / 2.0 and kl_mean > 0.0:
                            self.learning_rate = min(1e-2, self.learning_rate * 1.5)
                        for param_group in self.optimizer.param_groups:
                            param_group["lr"] = self.learning_rate
            ratio = torch.exp(actions_log_prob - torch.squeeze(old_log_prob))
            surrogate = -torch.squeeze(advantages) * ratio
            surrogate_clipped = -torch.squeeze(advantages) * torch.clamp(ratio, 1.0 - self.clip_param,
                                                                         1.0 + self.clip_param)
            surrogate_loss = torch.max(surrogate, surrogate_clipped).mean()
            if self.use_clipped_value_loss:
                value_clipped = old_values + (values - old_values).clamp(-self.clip_param, self.clip_param)
                value_losses = (values - returns).pow(2)
                value_losses_clipped = (value_clipped - returns).pow(2)
                value_loss = torch.max(value_losses, value_losses_clipped).mean()
            else:
                value_loss = (returns - values).pow(2).mean()
            entropy_mean = entropy.mean()
            loss = surrogate_loss + self.value_loss_coef * value_loss - self.entropy_coef * entropy_mean
        if not grads_zeroed_outside:
            self.optimizer.zero_grad()
        loss.backward()
        if self.is_multi_gpu:
            self.reduce_parameters()
        nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
        nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
        self.optimizer.step()
        loss_sums += torch.stack([value_loss.detach(), surrogate_loss.detach(), entropy_mean.detach()]).float()

    def _rollout_data(self) -> dict:
        """Flattened (T·N, …) views of the rollout storage (the advantages: a persistent copy, since
        ``compute_returns`` assigns a new tensor every iteration)."""
        st = self.storage
        adv = st.advantages.flatten(0, 1)
        if getattr(self, "_adv_buffer", None) is None or self._adv_buffer.shape != adv.shape:
            self._adv_buffer = torch.empty_like(adv)
        self._adv_buffer.copy_(adv)
        return {
            "obs": {k: v.flatten(0, 1) for k, v in st.observations.items()},
            "actions": st.actions.flatten(0, 1), "values": st.values.flatten(0, 1),
            "returns": st.returns.flatten(0, 1), "log_prob": st.actions_log_prob.flatten(0, 1),
            "advantages": self._adv_buffer, "dist": tuple(p.flatten(0, 1) for p in st.distribution_params),
        }

    # ------------------------------------------------------------------ CUDA graph
    def _trainable_key(self) -> tuple:
        return tuple(p.requires_grad for p in self._params())

    def _params(self) -> list[nn.Parameter]:
        return [*self._raw_actor.parameters(), *self._raw_critic.parameters()]

    def _to_capturable(self) -> None:
        """Adam with a device learning rate and device step counters (needed inside a CUDA graph)."""
        dev = torch.device(self.device)
        self._lr_device = torch.tensor(float(self.learning_rate), dtype=torch.float64, device=dev)
        self._adam_lr = torch.tensor(float(self.learning_rate), dtype=torch.float32, device=dev)
        for group in self.optimizer.param_groups:
            group["capturable"] = True
            group["foreach"] = True
            group["lr"] = self._adam_lr
        for state in self.optimizer.state.values():
            if "step" in state:
                state["step"] = state["step"].to(device=dev, dtype=torch.float32)

    def _to_plain(self) -> None:
        """Back to rsl-rl's optimizer form (float learning rate, host step counters)."""
        if getattr(self, "_lr_device", None) is None:
            return
        self.learning_rate = float(self._lr_device)
        for group in self.optimizer.param_groups:
            group["capturable"] = False
            group["foreach"] = None
            group["lr"] = self.learning_rate
        for state in self.optimizer.state.values():
            if "step" in state:
                state["step"] = state["step"].detach().to("cpu", torch.float32)
        self._lr_device = None
        self._graph = None

    def _capture(self, data: dict, mini_batch_size: int) -> None:
        """Record one mini-batch step as a CUDA graph. The warm-up steps (on a side stream, as CUDA graph capture
        needs) change weights and optimizer state: both are restored afterwards."""
        params = self._params()
        saved_params = [p.detach().clone() for p in params]
        saved_state = {id(p): {k: v.clone() for k, v in self.optimizer.state[p].items()}
                       for p in params if p in self.optimizer.state}
        saved_lr = self._lr_device.clone()
        self._idx = torch.zeros(mini_batch_size, dtype=torch.long, device=self.device)
        self._idx.copy_(torch.arange(mini_batch_size, device=self.device))
        self._loss_sums = torch.zeros(len(LOSS_KEYS), device=self.device)
        side = torch.cuda.Stream(device=self.device)
        side.wait_stream(torch.cuda.current_stream(self.device))
        with torch.cuda.stream(side):
            for _ in range(3):
                self.optimizer.zero_grad(set_to_none=True)
                self._minibatch_step(data, self._idx, self._loss_sums, self._lr_device, grads_zeroed_outside=True)
        torch.cuda.current_stream(self.device).wait_stream(side)
        graph = torch.cuda.CUDAGraph()
        self.optimizer.zero_grad(set_to_none=True)  # backward inside the capture allocates the grads (overwritten)
        gc_on = gc.isenabled()
        gc.disable()
        try:
            with torch.cuda.graph(graph, capture_error_mode="thread_local"):
                self._minibatch_step(data, self._idx, self._loss_sums, self._lr_device, grads_zeroed_outside=True)
        finally:
            if gc_on:
                gc.enable()
        with torch.no_grad():
            for p, s in zip(params, saved_params):
                p.copy_(s)
            for p in params:
                if p not in self.optimizer.state:
                    continue
                state = self.optimizer.state[p]
                if id(p) in saved_state:
                    for k, v in saved_state[id(p)].items():
                        state[k].copy_(v)
                else:  # state created by the warm-up: back to Adam's initial (zero) state
                    for v in state.values():
                        v.zero_()
            self._lr_device.copy_(saved_lr)
            self._adam_lr.copy_(saved_lr)
        self._graph, self._graph_data, self._graph_mb = graph, data, mini_batch_size

    def _graph_valid(self, data: dict, mini_batch_size: int) -> bool:
        if self._graph is None or self._graph_mb != mini_batch_size or self._graph_key != self._trainable_key():
            return False
        old = self._graph_data
        same = all(old["obs"][k].data_ptr() == v.data_ptr() for k, v in data["obs"].items())
        for k in ("actions", "values", "returns", "log_prob", "advantages"):
            same &= old[k].data_ptr() == data[k].data_ptr()
        same &= all(a.data_ptr() == b.data_ptr() for a, b in zip(old["dist"], data["dist"]))
        return same

    # ------------------------------------------------------------------ update
    def update(self) -> dict[str, float]:
        if not self._eager_supported():
            self.last_update_mode = "rsl-rl"
            return super().update()
        st = self.storage
        batch_size = st.num_envs * st.num_transitions_per_env
        mini_batch_size = batch_size // self.num_mini_batches
        # the same random draw as rsl-rl's mini_batch_generator
        indices = torch.randperm(self.num_mini_batches * mini_batch_size, requires_grad=False, device=self.device)
        data = self._rollout_data()
        num_updates = self.num_learning_epochs * self.num_mini_batches
        if self._graph_supported():
            self.last_update_mode = "cuda-graph"
            if getattr(self, "_lr_device", None) is None:
                self._to_capturable()
            else:
                self._lr_device.fill_(float(self.learning_rate))  # a learning rate set from outside wins
                self._adam_lr.copy_(self._lr_device)
            if not self._graph_valid(data, mini_batch_size):
                self._capture(data, mini_batch_size)
                self._graph_key = self._trainable_key()
            self._loss_sums.zero_()
            for _ in range(self.num_learning_epochs):
                for i in range(self.num_mini_batches):
                    self._idx.copy_(indices[i * mini_batch_size:(i + 1) * mini_batch_size])
                    self._graph.replay()
            loss_sums = self._loss_sums
            self.learning_rate = float(self._lr_device)  # one read per update (the runner logs it)
        else:
            self.last_update_mode = "eager"
            self._to_plain()
            loss_sums = torch.zeros(len(LOSS_KEYS), device=self.device)
            for _ in range(self.num_learning_epochs):
                for i in range(self.num_mini_batches):
                    self._minibatch_step(data, indices[i * mini_batch_size:(i + 1) * mini_batch_size], loss_sums,
                                         None, grads_zeroed_outside=False)
        # observation normalizers from the whole rollout, as rsl-rl does after the epochs; the graph reads the std
        # buffer at a fixed address, so the new values are written into the old tensor
        obs = st.observations.flatten(0, 1)
        for model in (self.actor, self.critic):
            norm = getattr(model, "obs_normalizer", None)
            std_before = getattr(norm, "_std", None)
            model.update_normalization(obs)
            if std_before is not None and norm._std is not std_before:
                std_before.copy_(norm._std)
                norm._std = std_before
        means = (loss_sums / num_updates).tolist()
        st.clear()
        return dict(zip(LOSS_KEYS, means))

    # ------------------------------------------------------------------ checkpoints (rsl-rl's form)
    def save(self) -> dict:
        saved = super().save()
        saved["optimizer_state_dict"] = self._plain_optimizer_state(saved["optimizer_state_dict"])
        return saved

    def _plain_optimizer_state(self, state_dict: dict) -> dict:
        """A copy of the optimizer state in rsl-rl's form (float learning rate, host step counters); the live
        optimizer (and its captured graph) is left as it is."""
        capturable = getattr(self, "_lr_device", None) is not None
        lr = float(self._lr_device) if capturable else None
        groups = []
        for g in state_dict["param_groups"]:
            g = dict(g)
            if capturable:
                g.update(lr=lr, capturable=False, foreach=None)
            groups.append(g)
        state = {}
        for k, s in state_dict["state"].items():
            s = {n: (v.detach().clone() if torch.is_tensor(v) else v) for n, v in s.items()}
            if capturable and "step" in s:
                s["step"] = s["step"].to("cpu", torch.float32)
            state[k] = s
        return {"state": state, "param_groups": groups}

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        self._to_plain()  # the loaded optimizer state replaces the captured one: captured again at the next update
        return super().load(loaded_dict, load_cfg, strict)


def use_fast_ppo(runner, use_cuda_graph: bool = True) -> FastPPO:
    """Switch a runner's algorithm to :class:`FastPPO` in place (weights, optimizer and storage are kept)."""
    alg = runner.alg
    if not isinstance(alg, FastPPO):
        alg.__class__ = type("Fast" + type(alg).__name__, (FastPPO, type(alg)), {}) \
            if type(alg) is not PPO else FastPPO
    alg._fast_init(use_cuda_graph)
    return alg
