"""ACKTR's K-FAC on kfac-jax: building the optimizer the way Baselines' ``KfacOptimizer`` steps.

Baselines' ``baselines/acktr/kfac.py`` (early 2018, e.g. commit df2e846) preconditions the
gradient ``g`` with the inverse of the Kronecker-factored Fisher ``A (x) G + damping`` of every
dense / conv layer (eigendecomposition of both factors, damping added to the products of their
eigenvalues), rescales it by ``min(1, sqrt(clip_kl / (lr^2 g^T F^-1 g)))`` (the "KL clip", a trust
region) and applies it with TF's momentum optimizer at learning rate ``lr (1 - momentum)``.
kfac-jax expresses all of it:

* ``use_exact_inverses=True``: the inverse of ``A (x) G + damping I`` through eigendecompositions,
  as Baselines (not kfac-jax's default pi-adjusted factored damping);
* ``norm_constraint``: kfac-jax scales the preconditioned gradient ``u`` by
  ``min(1, sqrt(c / (a^2 u^T g)))`` where ``a`` is the step's learning rate. We step with
  ``a = lr (1 - momentum)`` (Baselines' momentum update, ``delta = momentum delta_prev - a u``),
  so ``c = clip_kl (1 - momentum)^2`` gives Baselines' clip exactly (``baselines_clip_args``,
  tested);
* ``estimation_mode="fisher_empirical"`` with the targets Baselines' Fisher losses use: the
  actions of the batch (they were sampled from the policy being updated, Baselines'
  ``-mean(logp(a))``) and, for a value output ``v``, ``v + N(0, 1)`` noise (Baselines'
  ``mean((v - stop_gradient(v + noise))^2)``), so the curvature statistics are Baselines' own.
  kfac-jax's empirical mode divides the output-side statistics by the batch size once more than
  Baselines does (Baselines' ``G`` is the batch mean of ``g g^T`` for per-example loss gradients
  ``g``; kfac-jax's, that over ``n``): every registration here carries the weight ``sqrt(n)``,
  which undoes it (tested against the factors computed by hand). Without it the damping would
  weigh ``n`` (2,500) times more against the curvature than in Baselines;
* parameters outside dense and conv layers (the Gaussian log-std, the Locomotor's oscillators)
  get a scaled-identity block: ``g / (1 + damping)``, next to Baselines' unpreconditioned
  gradient for them.

What kfac-jax cannot express, and what is done instead (docs/results/reduced-budget.md measures
whether it matters):

* Baselines' cold start (the first ``cold_iter`` updates are plain momentum SGD while the factors
  are averaged; ``cold_iter`` 1 for the MuJoCo policy, 50 for its value function, 10 on Atari): here
  K-FAC steps from the first update, with kfac-jax's bias-corrected moving average of the factors
  (its first estimate is the first batch's, later ones ``decay old + (1 - decay) new`` as
  Baselines);
* Baselines computes eigendecompositions asynchronously in a queue thread (``async=1``), so its
  steps use slightly stale inverses; here they are computed in the step, every
  ``inverse_every`` updates;

One detail kfac-jax does differently is put back by hand: with a changing learning rate (the
KL-adaptive step size, the annealed rate) TF's momentum multiplies the whole accumulated velocity by
the current rate, while kfac-jax keeps the velocity of the last step as it was. ``KfacStep``
rescales kfac-jax's velocity by ``lr_new / lr_old`` before each step, which makes the two the same
update (``ACKTRConfig.tf_momentum``, on by default). It matters to the step-size rule
(docs/results/reduced-budget.md): on InvertedPendulum-v5 (Baselines' settings, seed 1, 40k steps)
kfac-jax's own momentum keeps the KL at 0.020-0.037 over the last 8 iterations, ten times the
target, while the rule cuts the step size from 0.23 to 0.006; with the rescaling the KL stays near
the target (0.0024-0.0049) and the step size ends at its initial 0.03.

kfac-jax 0.0.8 was written against a JAX whose ``Primitive.get_bind_params`` returned
``(subfuns, params)``; JAX 0.10 returns the params alone (call primitives carry their
``subfuns`` inside). ``_patch_kfac_jax`` replaces kfac-jax's one caller of it with a version that
accepts both, so its graph matcher and tracer work with the JAX this project pins.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from scn.errors import ScnError


def _patch_kfac_jax() -> None:
    from kfac_jax._src import tag_graph_matcher as tgm

    if getattr(tgm.eval_jaxpr_eqn, "_scn_compat", False):
        return
    user_context = tgm.jex.source_info_util.user_context

    def eval_jaxpr_eqn(eqn, in_values):
        bind = eqn.primitive.get_bind_params(eqn.params)
        subfuns = ()
        if isinstance(bind, tuple):  # the JAX kfac-jax 0.0.8 was written for
            subfuns, bind = bind
        with user_context(eqn.source_info.traceback):
            out = eqn.primitive.bind(*subfuns, *in_values, **bind)
        return out if isinstance(out, list) else [out]

    eval_jaxpr_eqn._scn_compat = True
    tgm.eval_jaxpr_eqn = eval_jaxpr_eqn


def kfac():
    """The kfac_jax module, patched for this JAX (imported here, not at ``import scn``).

    kfac-jax 0.0.8 and the TensorFlow Probability substrate it imports use JAX names that JAX
    0.10 deprecates; their DeprecationWarnings (on import and when kfac-jax traces a step) are
    silenced for those two packages only, so a ``-W error`` run does not fail on them.
    """
    warnings.filterwarnings("ignore", category=DeprecationWarning,
                            module=r"(kfac_jax|tensorflow_probability)(\.|$)")
    import kfac_jax

    _patch_kfac_jax()
    return kfac_jax


def baselines_clip_args(learning_rate, momentum: float, clip_kl: float) -> tuple[Any, float]:
    """``(kfac-jax learning rate, kfac-jax norm_constraint)`` for Baselines' ``lr``, momentum
    and ``clip_kl``: see the module docstring."""
    return learning_rate * (1.0 - momentum), clip_kl * (1.0 - momentum) ** 2


def trust_region_scale(learning_rate: float, clip_kl: float, precon_grad_dot_grad: float) -> float:
    """Baselines' KL-clip coefficient ``min(1, sqrt(clip_kl / (lr^2 g^T F^-1 g)))``."""
    return float(min(1.0, np.sqrt(clip_kl / (learning_rate ** 2 * precon_grad_dot_grad))))


def make_optimizer(loss: Callable, estimator_loss: Callable, *, clip_kl: float, momentum: float,
                   stats_decay: float, inverse_every: int, estimator_rows: int | None = None,
                   max_grad_norm: float = 0.0, **extra):
    """A kfac-jax optimizer that steps like Baselines' ``KfacOptimizer``.

    Args:
        loss: ``(params, rng, batch) -> scalar``, the loss whose gradient is preconditioned.
        estimator_loss: ``(params, rng, batch) -> scalar``: the same forward, with the
            predictive distributions registered (``register_*``); kfac-jax estimates the
            curvature from these registrations, whatever scalar it returns.
        clip_kl, momentum: Baselines' values (see ``baselines_clip_args``).
        stats_decay: decay of the moving average of the Kronecker factors.
        inverse_every: updates between eigendecompositions (Baselines' ``kfac_update``).
        estimator_rows: the number of rows ``estimator_loss`` reads (a fixed-size slice of a
            padded batch); ``None``: the batch's leading size.
        max_grad_norm: clip the gradient's global norm before preconditioning (0: off).
        extra: more ``kfac_jax.Optimizer`` arguments (benchmarks/acktr_speed.py).
    """
    kfac_jax = kfac()
    grad_fn = jax.value_and_grad(loss)

    def value_and_grad(params, rng, batch):
        value, grads = grad_fn(params, rng, batch)
        if max_grad_norm > 0:
            norm = jnp.sqrt(sum(jnp.sum(g * g) for g in jax.tree.leaves(grads)))
            grads = jax.tree.map(lambda g: g * jnp.minimum(1.0, max_grad_norm / (norm + 1e-12)),
                                 grads)
        return value, grads

    kwargs = {}
    if estimator_rows is not None:
        kwargs["batch_size_extractor"] = lambda batch: estimator_rows
    return kfac_jax.Optimizer(
        value_and_grad_func=value_and_grad, l2_reg=0.0, value_func_has_rng=True,
        value_func_for_estimator=estimator_loss, estimation_mode="fisher_empirical",
        use_exact_inverses=True, norm_constraint=baselines_clip_args(1.0, momentum, clip_kl)[1],
        curvature_ema=stats_decay, curvature_update_period=1, inverse_update_period=inverse_every,
        num_burnin_steps=0, multi_device=False,
        layer_tag_to_block_ctor={"generic": kfac_jax.ScaledIdentity}, **kwargs, **extra)


def check_registered(optimizer, params, what: str) -> None:
    """Refuse a network whose weight matrices kfac-jax did not recognise as dense / conv layers
    (they would silently get the scaled-identity block instead of K-FAC)."""
    estimator = optimizer._estimator  # built by ``optimizer.init``
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(params)[0]]
    missed = []
    for indices, block in estimator.indices_to_block_map.items():
        if "KroneckerFactored" in type(block).__name__:
            continue
        missed += [paths[i] for i in indices if "kernel" in paths[i]]
    if missed:
        raise ScnError(f"ACKTR: kfac-jax does not recognise the layer(s) {', '.join(missed)} of "
                       f"the {what} as dense or conv layers, so it has no K-FAC block for them")


def register_gaussian(mean: jax.Array, log_std: jax.Array, actions: jax.Array) -> None:
    """Register ``N(mean, exp(log_std)^2)`` with the batch's actions as targets.

    kfac-jax's normal distribution takes one scalar variance; with per-dimension stds the
    standardised mean ``mean / std`` (std held constant) has unit variance and the same Fisher
    with respect to the network, ``diag(1 / std^2)`` on the mean.
    """
    std = jax.lax.stop_gradient(jnp.exp(log_std))
    kfac().register_normal_predictive_distribution(mean / std, actions / std, variance=1.0,
                                                   weight=_batch_weight(mean))


def register_categorical(logits: jax.Array, actions: jax.Array) -> None:
    kfac().register_categorical_predictive_distribution(logits, actions.astype(jnp.int32),
                                                        weight=_batch_weight(logits))


def _batch_weight(x: jax.Array) -> float:
    """``sqrt(batch size)``: makes kfac-jax's empirical statistics Baselines' (module docstring)."""
    return float(np.sqrt(x.shape[0]))


def register_value(value: jax.Array, noise: jax.Array, coef: float = 1.0) -> None:
    """Baselines' value Fisher loss ``coef mean((v - stop_gradient(v + noise))^2)``, noise
    ``N(0, 1)``: kfac-jax's squared error ``coef sum((t - v)^2) / n`` with targets ``v + noise``."""
    target = jax.lax.stop_gradient(value + noise)
    kfac().register_squared_error_loss(value[..., None], target[..., None],
                                       weight=coef * _batch_weight(value))


class KfacStep:
    """One kfac-jax optimizer with its state; ``step(params, batch, lr, damping)``.

    The state is a pytree; ``state_dict`` / ``load_state_dict`` turn it into numbered numpy
    leaves for the checkpoint (its structure comes from ``init`` on a batch of the same shapes).
    """

    def __init__(self, optimizer, params, batch, rng: jax.Array, what: str,
                 tf_momentum: bool = True):
        self.optimizer, self.tf_momentum = optimizer, tf_momentum
        self.state = optimizer.init(params, rng, batch)
        check_registered(optimizer, params, what)
        self.treedef = jax.tree.structure(self.state)
        self.count = 0
        self.last_lr = 0.0

    def step(self, params, batch, rng: jax.Array, learning_rate: float, momentum: float,
             damping: float):
        if self.tf_momentum and self.last_lr > 0 and learning_rate != self.last_lr:  # docstring
            ratio = learning_rate / self.last_lr
            state = self.state.copy()
            state.velocities = jax.tree.map(lambda v: v * ratio, state.velocities)
            self.state = state
        self.last_lr = float(learning_rate)
        params, self.state, stats = self.optimizer.step(
            params, self.state, rng, batch=batch, learning_rate=jnp.float32(learning_rate),
            momentum=jnp.float32(momentum), damping=jnp.float32(damping),
            global_step_int=self.count)
        self.count += 1
        return params, stats

    def state_dict(self) -> dict:
        leaves = jax.device_get(jax.tree.leaves(self.state))
        return {"count": self.count, "last_lr": self.last_lr,
                "leaves": {str(i): np.asarray(x) for i, x in enumerate(leaves)}}

    def load_state_dict(self, d: dict, where: str) -> None:
        template = jax.tree.leaves(self.state)
        leaves = [d["leaves"].get(str(i)) for i in range(len(template))]
        pairs = list(zip(leaves, template, strict=True))
        if len(d["leaves"]) != len(template) or any(
                x is None or np.shape(x) != np.shape(t) for x, t in pairs):
            raise ScnError(f"the K-FAC state in {where} does not match this version's layout "
                           "(written by another scn version?); it cannot be resumed: start a new "
                           "run")
        self.state = jax.tree.unflatten(self.treedef, [
            jnp.asarray(x, dtype=getattr(t, "dtype", None)) for x, t in pairs])
        self.count = int(d["count"])
        self.last_lr = float(d["last_lr"])
