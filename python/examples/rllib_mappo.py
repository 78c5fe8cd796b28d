"""MAPPO-style training of the mhs-des dispatchers with RLlib (PPO, new API
stack) on the PettingZoo AEC environment, reading what the ``mhs-des train
--recipe mappo`` actors and critic read.

The env is ``mhs_des.env(observation="features")`` wrapped in
``mhs_des.with_state``: each observation holds the agent's features
(``"observation"``: an incoming agent's 6 numbers per storage, a junction's
4), its ``action_mask``, and the global state (``"state"``: the paper's
observation without the agent id, pallets per loop, time elapsed, who
decides).

Two shared policies, chosen by ``policy_mapping_fn``: ``incoming`` (all
incoming agents: which storage) and ``junction`` (all junction agents: stay or
cross). The incoming actor scores every storage's row with one MLP (the same
weights for every storage, so it fits any plant) and masks the logits by the
``action_mask``; the junction actor is an MLP of its 4 numbers. Both share one
critic on the global state, as in the centralised-critic examples of RLlib's
multi-agent docs: the critic's weights live in the ``incoming`` module and the
``junction`` module holds a reference, so both value losses train the same
network once per update.

Local (starts a Ray instance on this machine):

    python examples/rllib_mappo.py --iters 50

Small and quick:

    python examples/rllib_mappo.py --layout mini --hours 0.05 --iters 3 --env-runners 1

On a cluster: start Ray on the nodes (``ray start --head`` on one,
``ray start --address=HEAD:6379`` on the others), install the ``mhs_des``
wheel and ``ray[rllib]``/``torch`` on every node (or pass
``--runtime-env-pip /shared/path/mhs_des-....whl``), then run this script on
the head node with ``--address auto`` (or set ``RAY_ADDRESS``) and raise
``--env-runners`` (rollout workers spread over the cluster) and
``--learners`` (with ``--learner-gpus`` for GPU learners).

Requires ``pip install "ray[rllib]" torch`` (not part of the CI
requirements: the deep-learning stack is several GB).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import ray
import torch
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.apis import ValueFunctionAPI
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.core.rl_module.torch import TorchRLModule
from ray.rllib.env.wrappers.pettingzoo_env import PettingZooEnv
from ray.tune.registry import register_env
from torch import nn

import mhs_des

# One critic per process and key, shared by the modules built in that process
# (the learner builds both policies' modules in one process).
_CRITICS: dict[str, nn.Module] = {}


def mlp(n_in: int, hidden: int, n_out: int) -> nn.Module:
    return nn.Sequential(
        nn.Linear(n_in, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, n_out)
    )


class MaskedActorSharedCritic(TorchRLModule, ValueFunctionAPI):
    """Actor: masked logits, for an incoming agent one per storage from an
    MLP of that storage's row, for a junction from an MLP of its features.
    Critic: MLP on the global state (``obs["state"]``), shared between the
    policies."""

    def setup(self):
        n_obs = self.observation_space["observation"].shape[0]
        n_state = self.observation_space["state"].shape[0]
        hidden = self.model_config.get("hidden", 64)
        n = self.action_space.n
        # An incoming agent's observation is one row per storage (action).
        self.rows = n_obs == n * len(mhs_des.INCOMING_FEATURES)
        self.actor = mlp(n_obs // n, hidden, 1) if self.rows else mlp(n_obs, hidden, n)
        key = self.model_config.get("critic_key", "mhs")
        critic = _CRITICS.get(key)
        if critic is None:
            critic = _CRITICS[key] = mlp(n_state, hidden, 1)
        if self.model_config.get("owns_critic", False):
            self.critic = critic  # registered: trained by this module's optimizer
        else:
            self._shared = [critic]  # not registered: shared, trained once

    def _critic(self) -> nn.Module:
        return self.critic if hasattr(self, "critic") else self._shared[0]

    def _forward(self, batch, **kwargs):
        obs = batch[Columns.OBS]
        x = obs["observation"]
        if self.rows:
            n = self.action_space.n
            logits = self.actor(x.reshape(*x.shape[:-1], n, -1)).squeeze(-1)
        else:
            logits = self.actor(x)
        logits = logits.masked_fill(obs["action_mask"] == 0, -1e9)
        return {Columns.ACTION_DIST_INPUTS: logits}

    def compute_values(self, batch, embeddings=None):
        return self._critic()(batch[Columns.OBS]["state"]).squeeze(-1)


def features_env(layout, hours, seed):
    """The AEC env on the actors' features, the global state in every
    observation."""
    return mhs_des.with_state(mhs_des.env(layout=layout, hours=hours, seed=seed, observation="features"))


def make_env(cfg):
    return PettingZooEnv(features_env(cfg.get("layout", "three_loop"), cfg.get("hours"), cfg.get("seed")))


def policy_mapping_fn(agent_id, episode=None, **kwargs):
    return agent_id.split("_", 1)[0]  # "incoming" or "junction"


def evaluate_modules(algo, layout, hours, seeds):
    """Greedy actions of the trained modules on evaluation seeds; throughput
    per seed."""
    modules = {pid: algo.get_module(pid) for pid in ("incoming", "junction")}
    out = []
    for s in seeds:
        env = features_env(layout, hours, s)
        env.reset()
        for agent in env.agent_iter():
            obs, _, term, trunc, _ = env.last()
            if term or trunc:
                env.step(None)
                continue
            m = modules[policy_mapping_fn(agent)]
            batch = {Columns.OBS: {k: torch.from_numpy(np.array(v[None])) for k, v in obs.items()}}
            with torch.no_grad():
                logits = m.forward_inference(batch)[Columns.ACTION_DIST_INPUTS]
            env.step(int(logits.argmax(-1)[0]))
        out.append(env.throughput)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--layout", default="three_loop", help="three_loop, tiny, mini or a .ron file")
    ap.add_argument("--hours", type=float, default=None, help="episode length (default: the layout's)")
    ap.add_argument("--iters", type=int, default=50)
    ap.add_argument("--env-runners", type=int, default=2)
    ap.add_argument("--learners", type=int, default=0, help="0: learn in the driver")
    ap.add_argument("--learner-gpus", type=float, default=0)
    ap.add_argument("--batch", type=int, default=4000, help="agent steps per training batch")
    ap.add_argument("--minibatch", type=int, default=500)
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--eval-seeds", type=int, default=5, help="evaluation episodes (seeds 0..k-1) at the end")
    ap.add_argument("--address", default=os.environ.get("RAY_ADDRESS"), help="Ray cluster (auto, HOST:PORT); default: local")
    ap.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local instance")
    ap.add_argument("--runtime-env-pip", default=None, help="a wheel or requirement Ray installs on every worker")
    args = ap.parse_args(argv)

    layout = mhs_des._env._resolve_layout(args.layout)
    runtime_env = {"pip": [args.runtime_env_pip]} if args.runtime_env_pip else None
    if args.address:
        ray.init(address=args.address, runtime_env=runtime_env)
    else:
        ray.init(num_cpus=args.num_cpus, runtime_env=runtime_env, include_dashboard=False)

    register_env("mhs_des", make_env)
    env_config = {"layout": layout, "hours": args.hours, "seed": 1_000_000}
    spec = MultiRLModuleSpec(
        rl_module_specs={
            "incoming": RLModuleSpec(
                module_class=MaskedActorSharedCritic, model_config={"hidden": args.hidden, "owns_critic": True}
            ),
            "junction": RLModuleSpec(module_class=MaskedActorSharedCritic, model_config={"hidden": args.hidden}),
        }
    )
    config = (
        PPOConfig()
        .environment("mhs_des", env_config=env_config)
        .multi_agent(policies={"incoming", "junction"}, policy_mapping_fn=policy_mapping_fn)
        .rl_module(rl_module_spec=spec)
        .env_runners(num_env_runners=args.env_runners, num_envs_per_env_runner=1)
        .learners(num_learners=args.learners, num_gpus_per_learner=args.learner_gpus)
        .training(
            train_batch_size_per_learner=args.batch,
            minibatch_size=args.minibatch,
            num_epochs=args.epochs,
            lr=args.lr,
            gamma=0.99,
            lambda_=0.95,
        )
    )
    algo = config.build_algo()
    try:  # the local learner (--learners 0) holds both modules
        mods = algo.learner_group._learner.module
        shared = mods["incoming"].critic is mods["junction"]._critic()
        n = sum(p.numel() for p in mods["incoming"].critic.parameters())
        print(f"shared critic: {'yes' if shared else 'NO'} ({n} parameters, trained through both policies)")
    except AttributeError:
        pass
    print(f"layout {os.path.basename(layout)}, hours {args.hours or 'layout default'}, "
          f"{args.env_runners} env runner(s), batch {args.batch}")
    print(f"{'iter':>4} {'agent steps':>11} {'episodes':>8} {'return mean':>11} {'s':>6}")
    t0 = time.perf_counter()
    for i in range(1, args.iters + 1):
        r = algo.train()
        er = r.get("env_runners", {})
        steps = r.get("num_env_steps_sampled_lifetime", er.get("num_env_steps_sampled_lifetime", 0))
        ret = er.get("episode_return_mean", float("nan"))
        eps = er.get("num_episodes_lifetime", er.get("num_episodes", 0))
        print(f"{i:>4} {int(steps or 0):>11} {int(eps or 0):>8} {ret:>11.2f} {time.perf_counter() - t0:>6.1f}")

    seeds = list(range(args.eval_seeds))
    if seeds:
        learned = evaluate_modules(algo, layout, args.hours, seeds)
        heur = [k["throughput"] for k in mhs_des.evaluate(layout, seeds, "high", "rule", args.hours)]
        rnd = [k["throughput"] for k in mhs_des.evaluate(layout, seeds, "random", "random", args.hours)]
        print(f"evaluation on seeds 0..{len(seeds) - 1} (greedy actions), mean throughput: "
              f"MAPPO {statistics.fmean(learned):.1f}, High+rule {statistics.fmean(heur):.1f}, "
              f"Random {statistics.fmean(rnd):.1f}")
    algo.stop()
    ray.shutdown()


if __name__ == "__main__":
    main()
