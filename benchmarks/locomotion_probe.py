"""Diagnostic: a standalone single-process PPO (rsl_rl's recipe) on the Go1 flat-ground batch.

Not the product's learner: one process steps ``QuadrupedBatch`` and runs PPO (GAE computed once per batch,
5 epochs x 4 random-sample minibatches, clipped value loss, adaptive-KL lr on the analytic Gaussian KL). It
exists to ask what the *environment* needs for forward velocity tracking to be learnt on this CPU, apart
from the actor-learner pipe: which inputs the policy and the critic read (``--actor`` / ``--critic``:
``paper`` = the Appendix B observation, ``noscan`` = without its 792 scandots, ``priv`` = noscan plus base
linear and joint velocities) and how many robots feed one update (``--envs``). Prints a line every 20
updates (rate, ETA) and writes ``benchmarks/results/locomotion_probe_<tag>.json``.

    python benchmarks/locomotion_probe.py --tag G --actor noscan --critic priv --envs 256 --total 3e6
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import machine, save_results  # noqa: E402

WALK_WEIGHTS = {"tracking_lin_vel": 1.0, "tracking_ang_vel": 0.5, "lin_vel_z": -2.0, "ang_vel_xy": -0.05,
                "torques": -2e-4, "dof_acc": -2.5e-7, "collision": 0.0, "action_rate": -0.01,
                "feet_air_time": 1.0, "dof_pos_limits": -10.0}  # locomotion-quick's weights


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tag", required=True)
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--steps", type=int, default=24, help="rollout length per update")
    p.add_argument("--total", type=float, default=3e6, help="env steps")
    p.add_argument("--actor", choices=("paper", "noscan", "priv"), default="noscan")
    p.add_argument("--critic", choices=("paper", "noscan", "priv"), default="priv")
    p.add_argument("--normalize", type=int, default=1, help="running observation normalisation (1) or none (0)")
    p.add_argument("--forward", type=int, default=1, help="commands vx ~ U(0, 1) only (1) or the full ranges (0)")
    p.add_argument("--columns", type=int, default=0,
                   help="minibatches of whole robot trajectories (1, as the learner's) or of random steps (0)")
    p.add_argument("--smoothness", type=float, default=0.0, help="weight of the progressive-training smoothness reward")
    p.add_argument("--norm-at-update", type=int, default=0,
                   help="fold each batch into the normaliser when updating (1, as the learner did) or while acting (0)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    import torch

    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    from actors.envs.quadruped.batch import QuadrupedBatch
    from actors.envs.quadruped.commands import CommandConfig
    from actors.envs.quadruped.config import QuadrupedConfig
    from actors.envs.quadruped.observations import OBS_LAYOUT, OBS_SIZE

    commands = CommandConfig(lin_vel_x=(0.0, 1.0), lin_vel_y=(0.0, 0.0), yaw_rate=(0.0, 0.0)) if args.forward \
        else CommandConfig()
    env = QuadrupedBatch("flat", args.envs, 1.0, seed=args.seed,
                         config=QuadrupedConfig(reward_weights=WALK_WEIGHTS, commands=commands, privileged_obs=True,
                                                smoothness_weight=args.smoothness))
    scan_end = sum(OBS_LAYOUT["scandots"])
    views = {"paper": np.arange(OBS_SIZE), "noscan": np.arange(scan_end, OBS_SIZE),
             "priv": np.arange(scan_end, env.observation_size)}
    a_idx, c_idx = views[args.actor], views[args.critic]
    ppo = _PPO(len(a_idx), len(c_idx), bool(args.normalize), bool(args.columns), bool(args.norm_at_update))
    E, T = args.envs, args.steps
    obs = env.reset()
    ep_len, ep_track = np.zeros(E), np.zeros(E)
    done_len: list[float] = []
    done_track: list[float] = []
    log: list[dict] = []
    total, it, t0 = 0, 0, time.time()
    while total < args.total:
        buf = ppo.rollout_start()
        for _ in range(T):
            act = ppo.act(obs[:, a_idx], obs[:, c_idx], buf)
            obs, rew, term, trunc, info = env.step(act)
            ep_len += 1
            ep_track += info["reward_terms"]["tracking_lin_vel"]
            boot = ppo.value(info["final_obs"][:, c_idx]) * trunc if trunc.any() else 0.0
            ppo.record(buf, rew.astype(np.float64) + 0.99 * boot, term | trunc)
            for i in np.flatnonzero(term | trunc):
                done_len.append(ep_len[i])
                done_track.append(ep_track[i] / ep_len[i])
                ep_len[i] = ep_track[i] = 0
        ppo.update(buf, obs[:, c_idx])
        total += T * E
        it += 1
        if it % 20 == 0:
            el = time.time() - t0
            rec = {"updates": it, "steps": total, "sps": total / el,
                   "length": float(np.mean(done_len[-200:])) if done_len else 0.0,
                   "tracking_lin_vel": float(np.mean(done_track[-200:])) if done_track else 0.0,
                   "std": ppo.std(), "lr": ppo.lr, "mean_abs": buf["mean_abs"]}
            log.append(rec)
            eta = (args.total - total) / max(1.0, total / el)
            print(f"{total:>10,} steps | {rec['sps']:5.0f} SPS | length {rec['length']:6.1f} | tracking "
                  f"{rec['tracking_lin_vel']:.4f} of 0.02 | std {rec['std']:.2f} | lr {ppo.lr:.1e} | ETA {eta:4.0f} s",
                  flush=True)
    out = save_results(f"locomotion_probe_{args.tag}", {"args": vars(args), "machine": machine(), "log": log})
    print(f"written to {out}")


class _PPO:
    """rsl_rl's PPO: Gaussian actor and critic MLPs (256, 128, ELU), GAE(0.95), clip 0.2, 5 x 4 minibatches."""

    def __init__(self, actor_in: int, critic_in: int, normalize: bool, columns: bool = False,
                 norm_at_update: bool = False) -> None:
        import torch
        from torch import nn

        self.torch, self.nn = torch, nn
        self.actor, self.critic = self._mlp(actor_in, 12), self._mlp(critic_in, 1)
        self.stats = {k: [torch.zeros(n, dtype=torch.float64), torch.ones(n, dtype=torch.float64), 1e-4]
                      for k, n in (("a", actor_in), ("c", critic_in))}
        self.normalize, self.columns, self.norm_at_update = normalize, columns, norm_at_update
        self.log_std = nn.Parameter(torch.zeros(12))
        self.params = list(self.actor.parameters()) + list(self.critic.parameters()) + [self.log_std]
        self.lr = 1e-3
        self.opt = torch.optim.Adam(self.params, lr=self.lr)

    def _mlp(self, n_in: int, n_out: int):
        nn = self.nn
        return nn.Sequential(nn.Linear(n_in, 256), nn.ELU(), nn.Linear(256, 128), nn.ELU(), nn.Linear(128, n_out))

    def _norm(self, key: str, x, update: bool = False):
        torch = self.torch
        x = torch.as_tensor(x, dtype=torch.float32)
        if not self.normalize:
            return x
        mean, var, count = self.stats[key]
        if update:
            xb = x.double()
            bm, bv, n = xb.mean(0), xb.var(0, unbiased=False), xb.shape[0]
            tot = count + n
            d = bm - mean
            mean = mean + d * n / tot
            var = (var * count + bv * n + d ** 2 * count * n / tot) / tot
            self.stats[key] = [mean, var, tot]
        return ((x - mean.float()) / (var.float() + 1e-8).sqrt()).clamp(-5, 5)

    def std(self) -> float:
        return float(self.log_std.detach().exp().mean())

    def value(self, critic_obs) -> np.ndarray:
        with self.torch.no_grad():
            return self.critic(self._norm("c", critic_obs)).squeeze(-1).numpy()

    def rollout_start(self) -> dict:
        return {k: [] for k in ("a", "c", "act", "logp", "val", "mu", "rew", "done")}

    def act(self, actor_obs, critic_obs, buf: dict) -> np.ndarray:
        torch = self.torch
        with torch.no_grad():
            live = not self.norm_at_update
            a, c = self._norm("a", actor_obs, update=live), self._norm("c", critic_obs, update=live)
            mu, std = self.actor(a), self.log_std.exp()
            act = mu + std * torch.randn_like(mu)
            buf["logp"].append(torch.distributions.Normal(mu, std).log_prob(act).sum(-1))
            buf["val"].append(self.critic(c).squeeze(-1))
        for k, v in (("a", torch.as_tensor(actor_obs)), ("c", torch.as_tensor(critic_obs)), ("act", act), ("mu", mu)):
            buf[k].append(v)
        return act.numpy()

    def record(self, buf: dict, reward: np.ndarray, done: np.ndarray) -> None:
        buf["rew"].append(self.torch.as_tensor(reward, dtype=self.torch.float32))
        buf["done"].append(self.torch.as_tensor(done, dtype=self.torch.float32))

    def update(self, buf: dict, last_critic_obs) -> None:
        torch, nn = self.torch, self.nn
        B = {k: torch.stack(v) for k, v in buf.items() if isinstance(v, list)}
        T, E = B["rew"].shape
        last_v = torch.as_tensor(self.value(last_critic_obs))
        adv, gae = torch.zeros(T, E), torch.zeros(E)
        for t in reversed(range(T)):
            nxt = last_v if t == T - 1 else B["val"][t + 1]
            keep = 1 - B["done"][t]
            gae = B["rew"][t] + 0.99 * nxt * keep - B["val"][t] + 0.99 * 0.95 * keep * gae
            adv[t] = gae
        ret = (adv + B["val"]).reshape(-1)
        flat = {k: v.reshape(T * E, *v.shape[2:]) for k, v in B.items()}
        if self.norm_at_update:  # the learner's old order: fold the batch in, then compute the loss
            self._norm("a", flat["a"], update=True)
            self._norm("c", flat["c"], update=True)
        adv = adv.reshape(-1)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        old_std = self.log_std.detach().exp().clone()
        n, mb = T * E, T * E // 4
        for _ in range(5):
            if self.columns:  # whole columns: sample k of robot e sits at k * E + e
                cols = torch.randperm(E).reshape(4, -1)
                perm = (torch.arange(T)[None, :, None] * E + cols[:, None, :]).reshape(-1)
            else:
                perm = torch.randperm(n)
            for j in range(4):
                ix = perm[j * mb:(j + 1) * mb]
                mu, std = self.actor(self._norm("a", flat["a"][ix])), self.log_std.exp()
                with torch.no_grad():  # analytic KL(old || new), rsl_rl's schedule
                    kl = (torch.log(std / old_std) + (old_std ** 2 + (flat["mu"][ix] - mu) ** 2) / (2 * std ** 2)
                          - 0.5).sum(-1).mean().item()
                    self.lr = max(1e-5, self.lr / 1.5) if kl > 0.02 else min(1e-2, self.lr * 1.5) if kl < 0.005 \
                        else self.lr
                    for g in self.opt.param_groups:
                        g["lr"] = self.lr
                dist = torch.distributions.Normal(mu, std)
                ratio = torch.exp(dist.log_prob(flat["act"][ix]).sum(-1) - flat["logp"][ix])
                pg = -torch.min(ratio * adv[ix], ratio.clamp(0.8, 1.2) * adv[ix]).mean()
                v = self.critic(self._norm("c", flat["c"][ix])).squeeze(-1)
                v_clip = flat["val"][ix] + (v - flat["val"][ix]).clamp(-0.2, 0.2)
                vl = torch.max((v - ret[ix]) ** 2, (v_clip - ret[ix]) ** 2).mean()
                loss = pg + vl - 0.01 * dist.entropy().sum(-1).mean()
                self.opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(self.params, 1.0)
                self.opt.step()
        buf["mean_abs"] = float(flat["mu"].abs().mean())


if __name__ == "__main__":
    main()
