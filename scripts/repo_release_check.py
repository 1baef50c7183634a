"""Check that alda's RePo computes the authors' release's update, number for number.

Both codes get the same weights, the same batch of sequences and the same noise in every
Gaussian draw (eps = --noise everywhere, so the order in which each code draws does not
matter); their optimisers' steps are turned off, and the script compares what one update
computes: the filter's beliefs and states, the KL, the reward loss and the gradient of the
model's loss on every encoder, RSSM and reward-model parameter, the actor's loss and
gradient on imagined rollouts, and the value function's loss and gradient.

    git clone https://github.com/zchuning/repo /tmp/repo_release
    .venv/bin/python scripts/repo_release_check.py --release /tmp/repo_release
    .venv/bin/python scripts/repo_release_check.py --release /tmp/repo_release \\
        --checkpoint runs/comparison_cartpole/cartpole-balance__repo__seed1

With --checkpoint the weights are a RePo run's final checkpoint and the sequences come
from its replay buffer (stretches inside one episode); without it, fresh weights and
random frames. The release is imported from the given folder, never copied into alda:
its logger (wandb) and its package's other algorithms are not needed and not imported.

What differs by design is printed beside the figures: the release's reward mean counts a
masked step (the script prepends a step so that the release's filter, which never embeds
a sequence's first frame, steps through the same frames as ours), and its action entropy
is taken at the states the actions lead to (alda: where they are taken). The release also
clips the model's gradient together with its pixel decoder's (a probe that trains nothing
else, left out of alda); the script reports both norms.
"""

from __future__ import annotations

import argparse
import math
import sys
import types
from dataclasses import fields
from pathlib import Path

import torch
import torch.distributions.normal as normal_module

from alda.agents.repo import RePo, RePoConfig


def import_release(release: Path) -> tuple[types.ModuleType, types.ModuleType]:
    """The release's RePo module and its common.utils, from its source folder."""
    if not (release / "algorithms" / "repo" / "repo.py").is_file():
        sys.exit(f"repo_release_check: {release} is not a checkout of zchuning/repo "
                 "(no algorithms/repo/repo.py)")
    sys.path.insert(0, str(release))
    logger = types.ModuleType("common.logger")  # the release's logger needs wandb
    logger.Video = object
    sys.modules["common.logger"] = logger
    for name, path in (("algorithms", release / "algorithms"),
                       ("algorithms.repo", release / "algorithms" / "repo")):
        package = types.ModuleType(name)  # skip the package __init__s (every variant)
        package.__path__ = [str(path)]
        sys.modules[name] = package
    import algorithms.repo.repo as rel_repo
    import common.utils as rel_utils
    return rel_repo, rel_utils


def fix_noise(eps: float) -> None:
    """Every Gaussian draw of both codes returns eps: `randn_like` (RSSM, our actor) and
    the sampler behind Normal.rsample (our posterior, the release's actor)."""
    torch.randn_like = lambda x, **kw: torch.full_like(x, eps)
    normal_module._standard_normal = (
        lambda shape, dtype, device: torch.full(shape, eps, dtype=dtype, device=device))
    torch.nn.utils.clip_grad_norm_ = lambda params, max_norm, *a, **kw: torch.tensor(0.0)


class _Config(dict):
    __getattr__ = dict.__getitem__


def release_agent(rel_repo: types.ModuleType, rel_utils: types.ModuleType, c: object,
                  obs_shape: tuple[int, int, int], action_dim: int) -> object:
    """The release's RePo with alda's config values (train_repo.py's names)."""
    cfg = _Config(pixel_obs=True, embedding_size=1024, hidden_size=c.hidden_size,
                  belief_size=c.belief_size, state_size=c.state_size,
                  dense_activation_function="elu", cnn_activation_function="relu",
                  batch_size=c.batch_size, horizon=c.horizon, gamma=c.discount,
                  gae_lambda=c.lam, action_ent_coef=c.action_entropy, latent_ent_coef=0.0,
                  model_lr=c.model_lr, actor_lr=c.actor_lr, value_lr=c.value_lr,
                  grad_clip_norm=c.grad_clip, target_kl=c.target_kl, beta_lr=c.beta_lr,
                  init_beta=c.init_beta,
                  prior_train_steps=c.kl_balance / (1 - c.kl_balance),
                  disag_model=False, inv_dynamics=False)
    rel_utils.set_gpu_mode(False)
    agent = object.__new__(rel_repo.RePo)  # its __init__ builds a buffer and environments
    agent.c, agent.device = cfg, torch.device("cpu")
    agent.logger = types.SimpleNamespace(record=lambda *a, **kw: None)
    space = types.SimpleNamespace
    agent.build_models(cfg, space(observation_space=space(shape=obs_shape),
                                  action_space=space(shape=(action_dim,))))
    for opt in (agent.model_optimizer, agent.actor_optimizer, agent.value_optimizer,
                agent.beta_optimizer):
        opt.step = lambda *a, **kw: None  # keep the weights: the gradients are compared
    return agent


def parameter_pairs(rel: object, ours: RePo) -> list[tuple[str, torch.nn.Parameter,
                                                              torch.nn.Parameter]]:
    """(name, ours, release's) for every parameter of encoder, RSSM, reward, value, actor."""
    enc, rssm = rel.encoder, rel.transition_model
    modules = {"encoder.conv1": (ours.encoder.net[0], enc.conv1),
               "encoder.conv2": (ours.encoder.net[2], enc.conv2),
               "encoder.conv3": (ours.encoder.net[4], enc.conv3),
               "encoder.conv4": (ours.encoder.net[6], enc.conv4),
               "rssm.fc_input": (ours.rssm.fc_input, rssm.fc_embed_state_action),
               "rssm.gru": (ours.rssm.gru, rssm.rnn),
               "rssm.prior.0": (ours.rssm.prior_net[0], rssm.fc_embed_belief_prior),
               "rssm.prior.1": (ours.rssm.prior_net[2], rssm.fc_state_prior),
               "rssm.posterior.0": (ours.rssm.posterior_net[0], rssm.fc_embed_belief_posterior),
               "rssm.posterior.1": (ours.rssm.posterior_net[2], rssm.fc_state_posterior)}
    for i in range(4):  # alda's MLPs are Sequentials: Linear at every even index
        fc = f"fc{i + 1}"
        modules[f"reward.{fc}"] = (ours.reward_model[2 * i], getattr(rel.reward_model, fc))
        modules[f"value.{fc}"] = (ours.value[2 * i], getattr(rel.value_model, fc))
    for i in range(5):
        fc = f"fc{i + 1}"
        modules[f"actor.{fc}"] = (ours.actor.net[2 * i], getattr(rel.actor_model, fc))
    pairs = [(f"{name}.{pname}", po, pr)
             for name, (mo, mr) in modules.items()
             for (pname, po), (_, pr) in zip(mo.named_parameters(), mr.named_parameters(),
                                              strict=True)]
    ours_count = sum(1 for m in (ours.encoder, ours.rssm, ours.reward_model, ours.value,
                                 ours.actor) for _ in m.parameters())
    if len(pairs) != ours_count:
        raise RuntimeError(f"mapped {len(pairs)} of alda's {ours_count} parameters")
    return pairs


def batch_from_run(run: Path, agent: RePo, batch: int, length: int, seed: int):
    """A RePo run's final checkpoint into `agent`, and `batch` stretches of `length` steps
    inside one episode each from its replay buffer."""
    from alda.replay import ReplayBuffer, SequenceBatch
    from alda.run.checkpoint_files import load_checkpoint
    from alda.run.replay_chunks import ReplayStore, read_manifest

    checkpoints = sorted((run / "checkpoints").glob("step_*.pt"))
    if not checkpoints:
        sys.exit(f"repo_release_check: no checkpoint in {run / 'checkpoints'}")
    state = load_checkpoint(checkpoints[-1])
    if state["agent_name"] != "repo":
        sys.exit(f"repo_release_check: {checkpoints[-1]} is a {state['agent_name']} run, not repo")
    agent.load_train_state(state["agent"])
    ref = state["replay_manifest"]
    manifest = read_manifest(checkpoints[-1].with_name(ref["file"]), ref["sha256"])
    replay = ReplayBuffer(manifest["capacity"], tuple(manifest["frame_shape"]),
                          manifest["action_dim"], manifest["frame_stack"], seed=seed)
    ReplayStore(run / "replay").load(manifest, replay)
    kept: list[SequenceBatch] = []
    while sum(len(k.reward) for k in kept) < batch:
        seq = replay.sample_sequences(64, length)
        inside = ~seq.is_first[:, 1:].any(1) & seq.has_next[:, :-1].all(1)
        kept.append(SequenceBatch(*(getattr(seq, f.name)[inside] for f in fields(seq))))
    print(f"weights: {checkpoints[-1]} (step {state['step']}); {batch} stretches of "
          f"{length} steps from its replay ({manifest['total']} frames)")
    return SequenceBatch(*(torch.cat([getattr(k, f.name) for k in kept])[:batch]
                           for f in fields(SequenceBatch)))


def random_batch(batch: int, length: int, action_dim: int, seed: int):
    from alda.replay import SequenceBatch

    g = torch.Generator().manual_seed(seed)
    print(f"weights: fresh (torch seed {seed}); {batch} stretches of {length} random frames")
    frames = torch.randint(0, 256, (batch, length, 3, 64, 64), dtype=torch.uint8, generator=g)
    return SequenceBatch(frames,
                         torch.rand(batch, length, action_dim, generator=g) * 2 - 1,
                         torch.rand(batch, length, generator=g) * 8,
                         torch.ones(batch, length), torch.zeros(batch, length, dtype=torch.bool),
                         torch.ones(batch, length, dtype=torch.bool))


def relative(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.detach() - b.detach()).norm() / b.detach().norm().clamp(min=1e-12))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--release", type=Path, required=True, help="a checkout of zchuning/repo")
    ap.add_argument("--checkpoint", type=Path, help="a RePo run folder: its weights and replay")
    ap.add_argument("--batch", type=int, default=6, help="sequences (default 6)")
    ap.add_argument("--length", type=int, default=12, help="steps per sequence (default 12)")
    ap.add_argument("--noise", type=float, default=0.3, help="every Gaussian draw's eps")
    ap.add_argument("--action-entropy", type=float, default=RePoConfig().action_entropy,
                    help="the actor's entropy weight in both (0: the actor's gradients "
                         "must agree exactly; default: the release's 3e-4)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rel_repo, rel_utils = import_release(args.release.resolve())
    fix_noise(args.noise)

    torch.manual_seed(args.seed)
    B, L, action_dim = args.batch, args.length, 1
    config = RePoConfig(batch_size=B, sequence_length=L, action_entropy=args.action_entropy)
    ours = RePo((9, 64, 64), action_dim, config)
    if args.checkpoint:
        seq = batch_from_run(args.checkpoint, ours, B, L, args.seed)
    else:
        seq = random_batch(B, L, action_dim, args.seed)
    rel = release_agent(rel_repo, rel_utils, ours.config, (3, 64, 64), action_dim)
    pairs = parameter_pairs(rel, ours)
    with torch.no_grad():
        for _, po, pr in pairs:
            pr.copy_(po)
        rel.log_beta.copy_(ours.log_beta)
    model = [(n, po, pr) for n, po, pr in pairs if not n.startswith(("actor", "value"))]

    # alda: the filter, then each model term's gradient on its own, actor and value.
    model_loss, _, m = ours.model_losses(seq)
    filt = m["filter"]
    kl_term = model_loss - m["reward_loss"]
    params = [po for _, po, _ in model]
    g_reward = torch.autograd.grad(m["reward_loss"], params, retain_graph=True, allow_unused=True)
    # the prior and log_beta take no part in the reward loss: their gradient there is 0
    g_reward = [torch.zeros_like(p) if g is None else g for g, p in zip(g_reward, params)]
    g_kl = torch.autograd.grad(kl_term, params, retain_graph=True, allow_unused=True)
    actor_loss, value_loss, am = ours.actor_value_losses(filt)
    g_actor = torch.autograd.grad(actor_loss, list(ours.actor.parameters()), retain_graph=True)
    g_value = torch.autograd.grad(value_loss, list(ours.value.parameters()))

    # The release: a step before the first frame (blank frame, zero action, done) so that
    # its filter embeds the same frames as ours; then its own two update functions.
    def time_first(x: torch.Tensor, first: torch.Tensor) -> torch.Tensor:
        return torch.cat([first, x], 1).transpose(0, 1)
    obs = time_first(seq.frames.float() / 255 * 2 - 1, torch.zeros(B, 1, 3, 64, 64))
    actions = time_first(seq.action, torch.zeros(B, 1, action_dim))
    rewards = time_first(seq.reward, torch.zeros(B, 1))[..., None]
    nonterms = time_first(torch.ones(B, L), torch.zeros(B, 1))[..., None]
    logged: dict[str, float] = {}
    rel.logger.record = lambda k, v, **kw: logged.__setitem__(k, v)
    beliefs, states = rel.train_dynamics(obs, actions, rewards, nonterms)
    g_rel_model = [pr.grad for _, _, pr in model]
    decoder_norm = math.sqrt(sum(float((p.grad ** 2).sum()) for p in rel.obs_model.parameters()))
    rel.train_actor_critic(beliefs.flatten(0, 1), states.flatten(0, 1))

    const = 0.5 * math.log(2 * math.pi)  # the release's losses are Gaussian NLLs
    worst_model = max((relative((L - 1) / L * gr + gk, grl), n)
                      for (n, _, _), gr, gk, grl in zip(model, g_reward, g_kl, g_rel_model)
                      if grl is not None)
    model_norm = math.sqrt(sum(float((gr + gk).pow(2).sum()) for gr, gk in zip(g_reward, g_kl)))
    worst_actor = max(relative(a, p.grad) for a, p in zip(g_actor, rel.actor_model.parameters()))
    worst_value = max(relative(a, p.grad) for a, p in zip(g_value, rel.value_model.parameters()))
    rows = [
        ("filter beliefs (relative error)", f"{relative(filt['belief'], beliefs):.2e}", ""),
        ("posterior states (relative error)", f"{relative(filt['state'], states):.2e}", ""),
        ("KL(posterior || prior), nats", f"{float(m['kl']):.6f}", f"{logged['train/kl_div']:.6f}"),
        ("reward loss, as the release's mean",
         f"{(float(m['reward_loss']) + const) * (L - 1) / L:.6f}",
         f"{logged['train/reward_loss']:.6f}"),
        ("model gradient: worst relative error", f"{worst_model[0]:.2e} ({worst_model[1]})", ""),
        ("actor loss", f"{float(actor_loss):.6f}", f"{logged['train/actor_loss']:.6f}"),
        ("action entropy (different states)", f"{float(am['entropy']):.6f}",
         f"{logged['train/action_entropy']:.6f}"),
        ("actor gradient: worst relative error", f"{worst_actor:.2e}", ""),
        ("value loss", f"{float(value_loss) + const:.6f}", f"{logged['train/value_loss']:.6f}"),
        ("value gradient: worst relative error", f"{worst_value:.2e}", ""),
        ("model gradient norm / decoder's (clip 100)", f"{model_norm:.2f}", f"{decoder_norm:.2f}"),
    ]
    print(f"{B} sequences of {L} steps, eps = {args.noise}, action entropy weight "
          f"{ours.config.action_entropy}")
    print(f"{'':44s} {'alda':>26s} {'release':>12s}")
    for name, a, r in rows:
        print(f"{name:44s} {a:>26s} {r:>12s}")


if __name__ == "__main__":
    main()
