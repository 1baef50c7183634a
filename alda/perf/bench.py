"""`alda bench`: update speed (fp32, bf16, and the straightforward separate-pass
computation as a baseline measured in the same run), achieved GFLOP/s counted with
`torch.utils.flop_counter`, data-collection and evaluation speed, replay bytes per
transition."""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
import platform
import time
from typing import Any

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from alda.agents import agent_class, ensure_registered, make, set_batch_size, worker_imports
from alda.agents.sac_alda import SeparatePassesALDA
from alda.config import SpeedConfig, build_dataclass, parse_overrides
from alda.envs import make_env
from alda.errors import AldaError
from alda.networks import conv_layers, run_in_channels_last
from alda.perf.fastpath import resolve_precision
from alda.perf.runtime import allocator_state, cpu_model, tune_allocator
from alda.replay import ReplayBuffer, StateReplay

OBS = (9, 64, 64)


def bench_observation(agent_name: str, task: str) -> tuple[int, ...]:
    """What the timed agent reads: 64x64 frame stacks, or for a state agent (sac_state,
    repo_state) the task's state vector."""
    if agent_class(agent_name).observation != "state":
        return OBS
    env = make_env(task, observation="state")
    try:
        return tuple(env.observation_space.shape)
    finally:
        env.close()


def build_variant(agent_name: str, variant: dict[str, Any], action_dim: int,
                  batch_size: int = 128, obs_shape: tuple[int, ...] = OBS) -> Any:
    """The agent a bench variant times: `{"agent": settings, "speed": the speed section,
    "separate_passes": the reference computation (alda only)}`; an agent of transitions
    draws `batch_size` of them, as in a run."""
    cls = SeparatePassesALDA if variant.get("separate_passes") else agent_class(agent_name)
    cfg = build_dataclass(cls.config_class, dict(variant.get("agent", {})), prefix="agent")
    speed = build_dataclass(SpeedConfig, dict(variant.get("speed", {})), prefix="speed")
    agent = cls(obs_shape, action_dim, cfg)
    if cls.samples == "transitions":
        set_batch_size(agent, batch_size)
    return agent.use_speed(speed)


def _filled_replay(action_dim: int, n: int = 2000, seed: int = 0, side: int = 64,
                   obs_shape: tuple[int, ...] = OBS) -> ReplayBuffer:
    """A replay of `n` transitions of random side x side frames, or of random state
    vectors where `obs_shape` is one (a state agent's), episodes of 250."""
    rng = np.random.default_rng(seed)
    if len(obs_shape) == 1:
        states = StateReplay(n + 10, obs_shape[0], action_dim, seed=seed)
        for i in range(n):
            if i % 250 == 0:
                states.add_first(rng.normal(size=obs_shape).astype(np.float32))
            states.add(rng.uniform(-1, 1, action_dim), 0.0,
                       rng.normal(size=obs_shape).astype(np.float32), False)
        return states
    obs = (9, side, side)
    buf = ReplayBuffer(n + 10, (3, side, side), action_dim, 3, seed=seed)
    for i in range(n):
        if i % 250 == 0:
            buf.add_first(rng.integers(0, 256, obs, dtype=np.uint8))
        buf.add(rng.uniform(-1, 1, action_dim), 0.0,
                rng.integers(0, 256, obs, dtype=np.uint8), False)
    return buf


class OneBatch:
    """A replay buffer stand-in whose every sample is one given batch: what is timed is the
    agent's own `update(replay, step)`, on batches drawn in advance."""

    def __init__(self, batch: Any):
        self.batch = batch

    def sample(self, batch_size: int) -> Any:
        return self.batch

    def sample_sequences(self, batch_size: int, length: int) -> Any:
        return self.batch  # a SequenceBatch drawn in advance, for sequence agents


def sequence_shape(agent_name: str) -> tuple[int, int] | None:
    """(sequences, length) per update of an agent that samples sequences, else None."""
    cfg = agent_class(agent_name).config_class()
    if not hasattr(cfg, "sequence_length"):
        return None
    return int(cfg.batch_size), int(cfg.sequence_length)


def bf16_timed(bf16: str, device: torch.device) -> tuple[bool, str]:
    """Whether to time bf16 (`--bf16 auto|on|off`; auto: only where the hardware computes
    it natively, as speed.precision=auto decides), and why."""
    if bf16 in ("on", "off"):
        return bf16 == "on", f"--bf16 {bf16}"
    precision, why = resolve_precision("auto", device)
    return precision == "bf16", why


def variants_for(agent_name: str, bf16: bool = True) -> dict[str, dict[str, Any]]:
    """The variants timed for an agent: fp32 always; bf16 where the precision reaches it
    (conv stacks on the fast path, or an `autocast_update`) and `bf16`; for alda, the
    straightforward separate passes."""
    cls = agent_class(agent_name)
    fields = {f.name for f in dataclasses.fields(cls.config_class)}
    # An agent that updates in bursts (RePo: train_steps every train_every steps) is timed
    # per single update.
    burst = {"train_every": 1, "train_steps": 1} if "train_every" in fields else {}
    out: dict[str, dict[str, Any]] = {"fp32": {"agent": burst}}
    if cls.takes_precision() and bf16:
        out["bf16"] = {"agent": burst, "speed": {"precision": "bf16"}}
    if agent_name == "alda":
        out["fp32_straightforward"] = {"agent": burst, "separate_passes": True}
    return out


def with_speed(variant: dict[str, Any], **speed: Any) -> dict[str, Any]:
    """`variant` with speed settings added."""
    return {**variant, "speed": {**variant.get("speed", {}), **speed}}


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def _prepare(cfg: dict[str, Any], batches: list, action_dim: int, device: torch.device,
             agent_name: str = "alda", obs_shape: tuple[int, ...] = OBS) -> tuple[Any, float]:
    """An agent warmed up on `batches` and its GFLOP per update (counted over two).

    A torch.compile'd variant's FLOPs are counted on an eager twin: counting inside the
    compiled graphs (the counter hooks every module) left them recompiled slower than
    before, and the arithmetic is the same."""
    eager_cfg = with_speed(cfg, compile="off")
    batch_size = len(batches[0].reward)  # sequences: unused (the agent's own)
    torch.manual_seed(0)
    counted = build_variant(agent_name, eager_cfg, action_dim, batch_size, obs_shape).to(device)
    with FlopCounterMode(display=False) as counter:
        counted.update(OneBatch(batches[0]), 0)
        counted.update(OneBatch(batches[1]), 1)
    torch.manual_seed(0)
    compiled = cfg.get("speed", {}).get("compile", "off") != "off"
    agent = (build_variant(agent_name, cfg, action_dim, batch_size, obs_shape).to(device)
             if compiled else counted)
    for s in range(2):  # warm-up (allocator, oneDNN kernels, compilation)
        agent.update(OneBatch(batches[s]), s)
    return agent, counter.get_total_flops() / 2 / 1e9


def _faults() -> int:
    """Page faults (minor and major) of this process so far."""
    import resource

    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_minflt + u.ru_majflt


def _update_pair(agent: Any, batches: list, r: int, device: torch.device
                 ) -> tuple[float, float]:
    """Seconds and page faults per update over round r's pair (one update with the actor
    step, one without)."""
    _sync(device)
    f0 = _faults()
    t0 = time.perf_counter()
    agent.update(OneBatch(batches[r % 4]), 2 * r)
    agent.update(OneBatch(batches[(r + 1) % 4]), 2 * r + 1)
    _sync(device)
    dt = time.perf_counter() - t0
    return dt / 2, (_faults() - f0) / 2


def _child_main(conn: Any, cfg: dict[str, Any], batches: list, action_dim: int,
                device: str, agent_name: str = "alda",
                agent_modules: list[str] | tuple[str, ...] = (),
                obs_shape: tuple[int, ...] = OBS) -> None:
    """A variant timed in its own fresh process, which keeps glibc's default allocator
    (it never calls tune_allocator): what the authors' release runs with. It times one
    pair of updates on the parent's batches whenever the parent asks, so it is
    interleaved with the others while the parent waits. `agent_modules`: what the parent
    imported to know the agent (alda.agents.worker_imports)."""
    ensure_registered(agent_name, agent_modules)
    dev = torch.device(device)
    agent, gflop = _prepare(cfg, batches, action_dim, dev, agent_name, obs_shape)
    conn.send((gflop, allocator_state()))
    while (r := conn.recv()) is not None:
        conn.send(_update_pair(agent, batches, r, dev))


def time_updates(variants: dict[str, dict[str, Any]], batch_size: int, action_dim: int,
                 repeats: int, device: torch.device, buf: ReplayBuffer,
                 default_allocator: dict[str, dict[str, Any]] | None = None,
                 agent_name: str = "alda", obs_shape: tuple[int, ...] = OBS
                 ) -> dict[str, tuple[float, float, float]]:
    """{variant: (median ms per update, GFLOP per update, median page faults per update)}.

    The variants are timed interleaved, one pair of updates (one with the actor step, one
    without) each per round, so a slow spell of a shared machine hits them all alike and
    the ratios between them stay meaningful. `default_allocator` variants each run in a
    spawned process with the platform's default allocator settings (this process may
    have tuned its own, see alda/perf/runtime.py), interleaved the same way."""
    import multiprocessing as mp

    shape = sequence_shape(agent_name)
    batches = [buf.sample(batch_size) if shape is None else buf.sample_sequences(*shape)
               for _ in range(4)]
    agents, flops = {}, {}
    for name, cfg in variants.items():
        agents[name], flops[name] = _prepare(cfg, batches, action_dim, device, agent_name,
                                             obs_shape)
    children = {}
    ctx = mp.get_context("spawn")
    try:
        for name, cfg in (default_allocator or {}).items():
            conn, child_conn = ctx.Pipe()
            proc = ctx.Process(target=_child_main, daemon=True,
                               args=(child_conn, cfg, batches, action_dim, str(device),
                                     agent_name, worker_imports(agent_class(agent_name)),
                                     obs_shape))
            proc.start()
            flops[name], state = conn.recv()
            if state != "default":
                raise RuntimeError(f"bench variant {name}: child allocator is {state}")
            children[name] = (conn, proc)
        times: dict[str, list[float]] = {name: [] for name in flops}
        for r in range(repeats):
            for name, agent in agents.items():
                times[name].append(_update_pair(agent, batches, r, device))
            for name, (conn, _) in children.items():  # this process idles meanwhile
                conn.send(r)
                times[name].append(conn.recv())
    finally:
        for conn, proc in children.values():
            try:
                conn.send(None)
            except OSError:  # the child is gone already: nothing to stop
                pass
            proc.join(timeout=30)
    return {name: (1000 * float(np.median([x[0] for x in t])), flops[name],
                   float(np.median([x[1] for x in t]))) for name, t in times.items()}


def record_conv_calls(agent: Any, batch: Any, step: int = 0) -> list[dict[str, Any]]:
    """Every convolution call of one update: layer name (the target encoder's layers under
    their online names, as `channels_last_layers` applies to both), input shape and
    dtype, whether it ran with gradient, and whether its input needed one."""
    calls: list[dict[str, Any]] = []
    handles = []
    named = [*agent.conv_layers().items(),
             *((f"encoder.{n}", m) for n, m in conv_layers(agent.encoder_target).items())]
    for name, module in named:
        def hook(mod, args, name=name):
            x = args[0]
            calls.append({"name": name, "shape": tuple(x.shape), "dtype": x.dtype,
                          "grad": torch.is_grad_enabled() and any(
                              p.requires_grad for p in mod.parameters()),
                          "input_grad": x.requires_grad,
                          "autocast": torch.is_autocast_enabled(x.device.type)})
        handles.append(module.register_forward_pre_hook(hook))
    try:
        agent.update(OneBatch(batch), step)
    finally:
        for h in handles:
            h.remove()
    return calls


def _time_conv_calls(module: torch.nn.Module, calls: list[dict[str, Any]],
                     device: torch.device) -> float:
    """Seconds for `module` to run `calls` once: forward, and backward where the update
    needs it (random inputs and output gradients of the recorded shapes)."""
    total = 0.0
    for c in calls:
        x = torch.rand(c["shape"], device=device).to(c["dtype"])
        x.requires_grad_(c["input_grad"])
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=c["autocast"]):
            _sync(device)
            t0 = time.perf_counter()
            with torch.set_grad_enabled(c["grad"]):
                y = module(x)
            if c["grad"]:
                y.backward(torch.ones_like(y))
            _sync(device)
        total += time.perf_counter() - t0
        module.zero_grad(set_to_none=True)
    return total


def tune_layers(precision: str = "fp32", batch_size: int = 128, action_dim: int = 6,
                repeats: int = 5, device: torch.device | None = None,
                min_gain: float = 0.05, buf: ReplayBuffer | None = None) -> dict[str, Any]:
    """Time each encoder/decoder convolution as one update uses it, in NCHW and in
    channels-last (input converted in, output back), interleaved, median of `repeats`.
    Recommends the layers at least `min_gain` faster in channels-last: the value for
    `speed.channels_last_layers` on this machine and precision. `buf`: a filled replay
    to sample the recorded update's batch from (one is made when not given)."""
    device = device or torch.device("cpu")
    buf = buf or _filled_replay(action_dim, n=max(300, batch_size + 50))
    torch.manual_seed(0)
    agent = make("alda", OBS, action_dim, speed={"precision": precision}).to(device)
    # The recorded update only gives the calls' shapes; the timing below warms up itself.
    calls = record_conv_calls(agent, buf.sample(batch_size))
    layers: dict[str, Any] = {}
    for name, module in agent.conv_layers().items():
        mine = [c for c in calls if c["name"] == name]
        nchw = copy.deepcopy(module)
        nhwc = copy.deepcopy(module)
        run_in_channels_last(nhwc)
        times: dict[str, list[float]] = {"nchw": [], "channels_last": []}
        for m in (nchw, nhwc):
            _time_conv_calls(m, mine, device)  # warm-up (oneDNN primitive creation)
        for _ in range(repeats):
            for layout, m in (("nchw", nchw), ("channels_last", nhwc)):
                times[layout].append(_time_conv_calls(m, mine, device))
        layers[name] = {k: 1000 * float(np.median(v)) for k, v in times.items()}
        layers[name]["calls"] = len(mine)
    chosen = [n for n, v in layers.items() if v["channels_last"] < (1 - min_gain) * v["nchw"]]
    return {"precision": precision, "batch_size": batch_size, "layers": layers,
            "channels_last_layers": chosen,
            "override": "speed.channels_last_layers=[" + ",".join(chosen) + "]"}


def format_tuning(r: dict[str, Any]) -> str:
    lines = [f"conv layers, {r['precision']}, batch {r['batch_size']}: ms per update "
             "(forward, and backward where needed)",
             "| layer | calls | NCHW | channels-last | |", "|---|---|---|---|---|"]
    for name, v in r["layers"].items():
        mark = "channels-last" if name in r["channels_last_layers"] else ""
        lines.append(f"| {name} | {v['calls']} | {v['nchw']:.1f} | {v['channels_last']:.1f} "
                     f"| {mark} |")
    lines.append(f"use: {r['override']}")
    return "\n".join(lines)


def matmul_gflops(dtype: torch.dtype, device: torch.device, n: int = 2048) -> float:
    a = torch.randn(n, n, device=device, dtype=dtype)
    b = torch.randn(n, n, device=device, dtype=dtype)
    for _ in range(2):
        a @ b
    _sync(device)
    t0 = time.perf_counter()
    reps = 5
    for _ in range(reps):
        a @ b
    _sync(device)
    return 2 * n**3 * reps / (time.perf_counter() - t0) / 1e9


def env_speed(task: str, suites: list[str], steps: int, device: torch.device,
              agent_name: str = "alda", agent_config: dict[str, Any] | None = None,
              speed_config: dict[str, Any] | None = None) -> dict[str, Any]:
    """Data collection (sampled actions) on train and evaluation (mean action) per suite:
    agent steps/s including the agent's forward pass; episodes/s from the episode length."""
    out: dict[str, Any] = {}
    observation = agent_class(agent_name).observation
    for suite in suites:
        env = make_env(task, suite, seed=0, observation=observation)
        agent = make(agent_name, env.observation_space.shape, env.action_space.shape[0],
                     dict(agent_config or {}), speed_config).to(device)
        agent.train(False)
        obs, _ = env.reset(seed=0)
        for mode in (["collect", "eval"] if suite == "train" else ["eval"]):
            t0 = time.perf_counter()
            for _ in range(steps):
                obs, _, term, trunc, _ = env.step(agent.act(obs, sample=mode == "collect"))
                if term or trunc:
                    obs, _ = env.reset()
            rate = steps / (time.perf_counter() - t0)
            key = "collect" if mode == "collect" else suite
            out[key] = {"steps_per_s": rate, "episodes_per_s": rate / env.max_agent_steps}
        env.close()
    return out


def tuned_variants(variants: dict[str, dict[str, Any]], bf16: bool, batch_size: int,
                   action_dim: int, repeats: int, device: torch.device, buf: ReplayBuffer
                   ) -> dict[str, Any]:
    """`tune_layers` in fp32 (and bf16): its results by precision, and a variant with the
    recommended channels-last layers added to `variants` for each that has any."""
    out = {}
    for precision in ("fp32", "bf16") if bf16 else ("fp32",):
        r = out[precision] = tune_layers(precision, batch_size, action_dim, repeats, device,
                                         buf=buf)
        if r["channels_last_layers"]:
            variants[f"{precision}_tuned_layers"] = with_speed(
                variants["fp32"], precision=precision,
                channels_last_layers=r["channels_last_layers"])
    return out


def run(batch_size: int = 128, action_dim: int = 6, repeats: int = 7, quick: bool = False,
        env_steps: int = 200, task: str = "walker-walk", compile_mode: str = "off",
        tune: bool = False, agent_name: str = "alda",
        agent_config: dict[str, Any] | None = None, bf16: str = "auto",
        only: tuple[str, ...] | None = None) -> dict[str, Any]:
    """`alda bench`'s measurements. `only`: time just these variants (e.g. fp32, bf16,
    bf16_compile_default), without the release-like and default-allocator baselines,
    and skip the environment timing (scripts/bench_agents.py's table)."""
    if tune and agent_name != "alda":
        raise AldaError("--tune-layers tunes ALDA's encoder/decoder layers; drop it for "
                        f"agent {agent_name!r}")
    tune_allocator()  # as every alda command runs; the release-like baseline does not
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    # bf16 is timed only where it is native or asked for: emulated, one update (and the
    # bf16 matmul below) take many minutes.
    time_bf16, bf16_why = bf16_timed(bf16, device)
    obs_shape = bench_observation(agent_name, task)
    buf = _filled_replay(action_dim, obs_shape=obs_shape)
    repeats = 2 if quick else repeats
    results: dict[str, Any] = {"update_ms": {}, "gflop_per_update": {}, "gflops_achieved": {},
                               "page_faults_per_update": {}}
    # Every variant starts from the agent's own settings given on the command line.
    variants = {k: {**v, "agent": {**(agent_config or {}), **v.get("agent", {})}}
                for k, v in variants_for(agent_name, time_bf16).items()}
    results["bf16"] = {"timed": time_bf16, "why": bf16_why}
    if tune:  # per-layer memory format, measured here, then timed with the others
        results["layer_tuning"] = tuned_variants(variants, time_bf16, batch_size, action_dim,
                                                 3 if quick else 5, device, buf)
    if compile_mode != "off":  # compilation takes minutes on a small CPU: opt-in
        for name in [n for n in ("fp32", "bf16") if n in variants]:
            variants[f"{name}_compile_{compile_mode}"] = with_speed(variants[name],
                                                                   compile=compile_mode)
    # The authors' release: separate passes, and the allocator's default settings; and
    # the fast path with those settings, to tell the two gains apart.
    default: dict[str, dict[str, Any]] = {"fp32_default_allocator": variants["fp32"]}
    if "fp32_straightforward" in variants:
        default = {"release_like": variants["fp32_straightforward"], **default}
    if only is not None:
        variants, default = {k: v for k, v in variants.items() if k in only}, {}
    for name, (ms, gflop, faults) in time_updates(variants, batch_size, action_dim, repeats,
                                                  device, buf, default_allocator=default,
                                                  agent_name=agent_name,
                                                  obs_shape=obs_shape).items():
        results["update_ms"][name] = ms
        results["page_faults_per_update"][name] = faults
        results["gflop_per_update"][name] = gflop
        results["gflops_achieved"][name] = gflop / (ms / 1000)
    peak32 = matmul_gflops(torch.float32, device)
    results["matmul_gflops"] = {"fp32": peak32}
    # The floor: this update's counted FLOPs (the unique frames only) at matmul speed.
    gflop = results["gflop_per_update"]
    results["floor_ms"] = {"fp32": 1000 * gflop["fp32"] / peak32}
    if "bf16" in gflop:
        peak16 = results["matmul_gflops"]["bf16"] = matmul_gflops(torch.bfloat16, device)
        results["floor_ms"]["bf16"] = 1000 * gflop["bf16"] / peak16
    ms = results["update_ms"]
    for key, base in (("speedup_vs_straightforward", "fp32_straightforward"),
                      ("speedup_vs_release_like", "release_like")):
        if base in ms:
            results[key] = {k: ms[base] / v for k, v in ms.items()
                            if k != base and (k in variants or base == "release_like")}
    results["allocator"] = {"this_process": allocator_state(),
                            **{k: "default" for k in default}}
    results["replay_bytes_per_transition"] = (
        ReplayBuffer(1000, (3, 64, 64), action_dim, 3) if obs_shape == OBS
        else StateReplay(1000, obs_shape[0], action_dim)).bytes_per_transition()
    # A state agent sees no camera: the visual suites do not apply to it.
    suites = ["train", "color_hard", "distracting_cs"] if obs_shape == OBS else ["train"]
    results["env"] = {} if only is not None else env_speed(
        task, suites, 50 if quick else env_steps, device, agent_name, agent_config)
    results["config"] = {"agent": agent_name, "observation": list(obs_shape),
                         "batch_size": batch_size,
                         "sequences": sequence_shape(agent_name),
                         "action_dim": action_dim, "repeats": repeats, "task": task}
    results["machine"] = {"cpu": cpu_model(), "cores": os.cpu_count(),
                          "torch_threads": torch.get_num_threads(), "device": str(device),
                          "gpu": torch.cuda.get_device_name() if device.type == "cuda" else None,
                          "torch": torch.__version__, "python": platform.python_version()}
    return results


def format_table(r: dict[str, Any]) -> str:
    m = r["machine"]
    lines = [format_tuning(t) + "\n" for t in r.get("layer_tuning", {}).values()]
    lines += [f"alda bench on {m['gpu'] or m['cpu']} ({m['cores']} cores, torch {m['torch']})",
             f"{r['config'].get('agent', 'alda')} update, "
             + (f"{r['config']['sequences'][0]} sequences of {r['config']['sequences'][1]}"
                if r["config"].get("sequences") else f"batch {r['config']['batch_size']}")
             + f", |A|={r['config']['action_dim']}:",
             "| variant | ms/update | updates/s | GFLOP/update | GFLOP/s | page faults/update |",
             "|---|---|---|---|---|---|"]
    for k, ms in r["update_ms"].items():
        lines.append(f"| {k} | {ms:.1f} | {1000 / ms:.2f} | "
                     f"{r['gflop_per_update'][k]:.1f} | {r['gflops_achieved'][k]:.1f} | "
                     f"{r['page_faults_per_update'][k]:.0f} |")
    fresh = " and ".join(k for k in r["allocator"] if k != "this_process")
    lines.append(f"allocator: {r['allocator']['this_process']} here; {fresh} run in fresh "
                 "processes with the default allocator")
    for key, what in (("speedup_vs_straightforward", "the straightforward computation"),
                      ("speedup_vs_release_like", "release_like")):
        if key in r:
            lines.append(f"speed-up over {what}: "
                         + ", ".join(f"{k} {v:.2f}x" for k, v in r[key].items()))
    f, p = r["floor_ms"], r["matmul_gflops"]
    lines.append("floor (counted FLOPs at large-matmul speed, "
                 + ", ".join(f"{v:.0f} GFLOP/s {k}" for k, v in p.items()) + "): "
                 + ", ".join(f"{k} {v:.0f} ms" for k, v in f.items()))
    if not r["bf16"]["timed"]:
        lines.append(f"bf16 not timed: {r['bf16']['why']} (--bf16 on times it anyway)")
    lines.append(f"replay: {r['replay_bytes_per_transition']:.0f} bytes per transition")
    lines.append(f"environment ({r['config']['task']}), agent steps/s with the agent's forward:")
    for k, v in r["env"].items():
        lines.append(f"  {k:15s} {v['steps_per_s']:6.1f} steps/s  "
                     f"{v['episodes_per_s']:.3f} episodes/s")
    return "\n".join(lines)


def agent_overrides(agent_name: str, items: list[str]) -> dict[str, Any]:
    """`agent.KEY=VALUE` items, checked against the agent's config (one clear error)."""
    keys = [f.name for f in dataclasses.fields(agent_class(agent_name).config_class)]
    out: dict[str, Any] = {}
    for key, value in parse_overrides(items, keys):
        if key.startswith("speed."):
            raise AldaError(f"alda bench times the speed variants itself (fp32, bf16 with "
                            f"--bf16, torch.compile with --compile, channels-last layers "
                            f"with --tune-layers): drop {key}")
        if not key.startswith("agent."):
            raise AldaError(f"alda bench takes agent settings only (agent.KEY=VALUE), got {key}")
        out[key.split(".", 1)[1]] = value
    build_dataclass(agent_class(agent_name).config_class, out, prefix="agent")  # validate
    return out


def main(args: argparse.Namespace) -> int:
    r = run(batch_size=args.batch_size, action_dim=args.action_dim, repeats=args.repeats,
            quick=args.quick, compile_mode=args.compile, tune=args.tune_layers,
            agent_name=args.agent, agent_config=agent_overrides(args.agent, args.overrides),
            bf16=args.bf16)
    print(json.dumps(r, indent=2) if args.json else format_table(r))
    return 0
