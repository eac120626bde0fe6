"""Which contacts end a policy's episodes on v2: the link pairs, their depth, and how near the joints are to their limits.

Runs a built-in policy (``nav_gym.evaluation.policies``: the reference by default) on the held-out episodes
(seeds ``--seed`` + i) and, for every episode that ends in a floor or self contact (``info["collision_floor"]``,
``info["collision_self"]``), prints at its last configuration each link pair outside the allowed-collision
matrix (``nav_gym.sim.collision``) that interpenetrates, with the depth, each link that is below the floor, and
the joints within ``--near`` rad of a limit. It ends with the count of episodes per pair.

    python scripts/contact_pairs.py --scenario sparse --episodes 100
    python scripts/contact_pairs.py --robot panda --scenario cluttered --episodes 100
"""

from __future__ import annotations

import collections
import dataclasses

import gymnasium as gym
import numpy as np
import tyro

import nav_gym
from nav_gym.evaluation.policies import load_policy_factory
from nav_gym.evaluation.runner import DEFAULT_SEED
from nav_gym.sim.collision import allowed_pairs, floor_allowed_links, link_indices


@dataclasses.dataclass(frozen=True)
class Args:
    """Which contacts end a policy's episodes on v2."""

    policy: str = "reference"
    """A built-in policy (nav_gym.evaluation.policies)."""
    robot: str = "kuka_iiwa"
    """Robot (nav_gym.robots.ROBOTS)."""
    scenario: str = "sparse"
    """Scenario."""
    episodes: int = 20
    """Episodes (seeds SEED + i)."""
    seed: int = DEFAULT_SEED
    """Reset seed of episode 0 (default: the held-out suite's)."""
    near: float = 0.15
    """A joint this near (rad) to a limit is listed."""
    env_id: str = nav_gym.ENV_ID
    """Env id (a version with floor_collision and self_collision, v2 on)."""


def _contacts(sim) -> tuple[list[tuple[float, str, str]], list[tuple[float, str]]]:
    """Returns the interpenetrating non-ACM link pairs (depth m, link, link) and the links below the floor."""
    c, body = sim.client, sim.robot_id
    name = {index: link for link, index in link_indices(c, body).items()}
    solid = sorted(index for index in name if c.getCollisionShapeData(body, index))
    allowed = allowed_pairs(c, body, sim.robot)
    pairs = []
    for a in solid:
        for b in solid:
            if a < b and (a, b) not in allowed:
                depth = min((point[8] for point in c.getClosestPoints(body, body, 0.0, linkIndexA=a, linkIndexB=b)),
                            default=0.0)
                if depth < 0.0:
                    pairs.append((depth, name[a], name[b]))
    floor = []
    checker = sim.collision_checker
    if checker is not None and checker.floor is not None:
        standing = floor_allowed_links(c, body, sim.robot)
        for link in solid:
            if link not in standing:
                depth = min((point[8] for point in c.getClosestPoints(body, checker.floor, 0.0, linkIndexA=link)),
                            default=0.0)
                if depth < 0.0:
                    floor.append((depth, name[link]))
    return sorted(pairs), sorted(floor)


def main(args: Args) -> None:
    env = gym.make(args.env_id, scenario=args.scenario, robot=args.robot)
    config = env.unwrapped.config
    if not (config.floor_collision or config.self_collision):
        raise SystemExit(f"{args.env_id} checks neither floor nor self contact (floor_collision and self_collision are "
                         "off): use NavGym/RedundantArmNav-v2 or later")
    policy = load_policy_factory(args.policy)(env)
    limits = None
    tally: collections.Counter[str] = collections.Counter()
    ended = collections.Counter()
    for i in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + i)
        sim = env.unwrapped.sim
        if limits is None:
            limits = np.array([sim.client.getJointInfo(sim.robot_id, j)[8:10] for j in sim.robot.arm_joints])
        done = False
        while not done:
            action, _ = policy.predict(obs)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        kinds = [kind for kind in ("obstacle", "floor", "self") if info.get(f"collision_{kind}")]
        ended["success" if info["is_success"] else (" and ".join(kinds) if kinds else "timeout")] += 1
        if not {"floor", "self"} & set(kinds):
            continue
        q, _ = sim.joint_state()
        pairs, floor = _contacts(sim)
        near = [f"q{j + 1} {q[j]:+.2f} (limit {limits[j, 0 if q[j] < 0 else 1]:+.2f})" for j in range(len(q))
                if min(q[j] - limits[j, 0], limits[j, 1] - q[j]) < args.near]
        print(f"seed {args.seed + i}: {' and '.join(kinds)} | "
              + "; ".join([f"{a}-{b} {depth * 1e3:.1f} mm" for depth, a, b in pairs]
                          + [f"{link}-floor {depth * 1e3:.1f} mm" for depth, link in floor])
              + f" | joints near a limit: {', '.join(near) or 'none'}")
        tally.update({f"{a}-{b}" for _, a, b in pairs} | {f"{link}-floor" for _, link in floor})
    env.close()
    print(f"{args.policy} on {args.env_id} {args.robot} {args.scenario}, seeds {args.seed}-{args.seed + args.episodes - 1}: "
          + ", ".join(f"{kind} {n}" for kind, n in sorted(ended.items())))
    for pair, n in tally.most_common():
        print(f"  {pair}: {n} episode(s)")


if __name__ == "__main__":
    main(tyro.cli(Args))
