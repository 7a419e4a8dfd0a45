#!/usr/bin/env python3
"""Capture-the-flag checks against the gym-multigrid 1.0.0 wheel (ENVS.md §1).

Usage (run by tests/tests/envs_interop.rs with the `ctf` interop environment):
  ctf.py MAP stats EPISODES SEED   uniformly random blue vs random-walk, 1v1: outcome counts
  ctf.py MAP rules                 reads cases as JSON on stdin, prints the wheel's answers
  ctf.py MAP speed STEPS           steps/s of 1v1 and 2v2 (random-walk and patrol), by hand

Prints one JSON document. The wheel's classes are imported directly (ENVS.md §3); after a
seeded reset the enemy policies are re-linked to the environment's new generator (§1.15).
"""
import json
import sys
import time

import numpy as np
from gym_multigrid.envs.ctf import Ctf1v1Env, CtFMvNEnv
from gym_multigrid.policy.ctf.heuristic import (
    FightPolicy,
    PatrolFightPolicy,
    PatrolPolicy,
    RwPolicy,
)
from gym_multigrid.policy.ctf.utils import a_star
from gym_multigrid.utils.map import closest_area_pos


def relink(env):
    for agent in env.agents:
        if hasattr(agent, "policy"):
            agent.policy.random_generator = env.np_random


def outcome(env):
    # ENVS.md §1.17 precedence, from the episode's game statistics.
    gs = env.game_stats
    if gs["red_flag_captured"]:
        return "flag_capture"
    if gs["blue_flag_captured"]:
        return "lost_flag"
    if all(gs["blue_agent_defeated"]):
        return "defeated"
    return "time_up"


def stats(map_path, episodes, seed):
    env = Ctf1v1Env(map_path=map_path, enemy_policy=RwPolicy(), observation_option="flattened")
    # _get_info only computes distances for the caller; it takes 80 % of a step (§1.11).
    env._get_info = lambda: {}
    rng = np.random.default_rng(seed + 1)
    counts = {}
    steps = 0
    env.reset(seed=seed)
    relink(env)
    for _ in range(episodes):
        while True:
            _, _, terminated, truncated, _ = env.step(int(rng.integers(0, 5)))
            steps += 1
            if terminated or truncated:
                break
        name = outcome(env)
        counts[name] = counts.get(name, 0) + 1
        env.reset()
    return {"episodes": episodes, "counts": counts, "steps": steps}


def place(env, positions, dead):
    """Puts every agent at its cell with its status, restoring the cells they leave."""
    for agent in env.agents:
        env.grid.set(*agent.pos, env.init_grid.get(*agent.pos))
    for agent, pos, d in zip(env.agents, positions, dead):
        agent.pos = np.array(pos)
        env.grid.set(pos[0], pos[1], agent)
        agent.terminated = d


def moves(map_path, cases):
    env1 = Ctf1v1Env(map_path=map_path, enemy_policy=RwPolicy(), observation_option="flattened")
    env2 = CtFMvNEnv(map_path=map_path, num_blue_agents=2, num_red_agents=2, enemy_policies=RwPolicy(),
                     observation_option="flattened")
    env1.reset(seed=0)
    env2.reset(seed=0)
    out = []
    for case in cases:
        env = env1 if len(case["pos"]) == 2 else env2
        place(env, case["pos"], case["dead"])
        if env is env1:
            env._is_red_agent_defeated = case["dead"][1]
        else:
            env._np_random = FixedOrder(case["order"])
        env._move_agents(list(case["actions"]))
        out.append([[int(a.pos[0]), int(a.pos[1])] for a in env.agents])
    return out


class FixedOrder:
    """A stand-in generator whose `shuffle` produces a given order."""

    def __init__(self, order):
        self.order = list(order)

    def shuffle(self, x):
        x[:] = self.order


class Capture:
    """A stand-in generator that records the candidates of a `choice` call."""

    def __init__(self):
        self.items = None

    def choice(self, items, p=None):
        if p is not None:
            return True
        self.items = [[int(c[0]), int(c[1])] for c in items]
        return items[0]


def patrol(map_path):
    env = Ctf1v1Env(map_path=map_path, enemy_policy=RwPolicy(), observation_option="flattened")
    field_map = env._field_map
    policy = PatrolPolicy(field_map=field_map)
    border = [[int(c[0]), int(c[1])] for c in policy.border]
    targets = {}
    width, height = field_map.shape
    for x in range(width):
        for y in range(height):
            cap = Capture()
            policy.random_generator = cap
            t = policy.get_target({}, (x, y))
            targets[f"{x},{y}"] = {"candidates": cap.items} if cap.items is not None else [int(t[0]), int(t[1])]
    return {"border": border, "targets": targets}


def fight_targets(map_path, cases):
    env = CtFMvNEnv(map_path=map_path, num_blue_agents=2, num_red_agents=2, enemy_policies=RwPolicy(),
                    observation_option="flattened")
    fight = FightPolicy(field_map=env._field_map)
    patrol_fight = PatrolFightPolicy(field_map=env._field_map)
    out = []
    for case in cases:
        obs = {"blue_agent": np.array(case["blue"]).flatten(),
               "red_territory": np.array(env.red_territory).flatten()}
        cap = Capture()
        patrol_fight.random_generator = cap
        pf = patrol_fight.get_target(obs, tuple(case["pos"]))
        f = fight.get_target(obs, tuple(case["pos"]))
        pf = {"candidates": cap.items} if cap.items is not None else [int(pf[0]), int(pf[1])]
        out.append({"fight": [int(f[0]), int(f[1])], "patrol_fight": pf})
    return out


def astar(map_path):
    env = Ctf1v1Env(map_path=map_path, enemy_policy=RwPolicy(), observation_option="flattened")
    field_map = env._field_map
    width, height = field_map.shape
    first = {}
    for sx in range(width):
        for sy in range(height):
            for tx in range(width):
                for ty in range(height):
                    path = a_star((sx, sy), (tx, ty), field_map)
                    step = path[1] if len(path) > 1 else (tx, ty)
                    first[f"{sx},{sy}->{tx},{ty}"] = [int(step[0]), int(step[1])]
    return first


def lists(map_path):
    env1 = Ctf1v1Env(map_path=map_path, enemy_policy=RwPolicy(), observation_option="flattened")
    env2 = CtFMvNEnv(map_path=map_path, num_blue_agents=2, num_red_agents=2, enemy_policies=RwPolicy(),
                     observation_option="flattened")
    obs1, _ = env1.reset(seed=0)
    obs2, _ = env2.reset(seed=0)
    cell = lambda c: [int(c[0]), int(c[1])]
    return {
        "blue_territory": [cell(c) for c in env1.blue_territory],
        "red_territory": [cell(c) for c in env1.red_territory],
        "obstacle": [cell(c) for c in env1.obstacle],
        "obs_1v1": [int(v) for v in obs1],
        "pos_1v1": [cell(a.pos) for a in env1.agents],
        "obs_2v2": [int(v) for v in obs2],
        "pos_2v2": [cell(a.pos) for a in env2.agents],
        "info_1v1": env1._get_info(),
        "info_2v2": env2._get_info(),
    }


def rules(map_path, cases):
    return {
        "lists": lists(map_path),
        "moves": moves(map_path, cases["moves"]),
        "patrol": patrol(map_path),
        "fight": fight_targets(map_path, cases["fight"]),
        "astar": astar(map_path),
    }


def speed(map_path, steps):
    def run(env, sample):
        env.reset(seed=0)
        relink(env)
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(sample())
            if term or trunc:
                env.reset()
        return steps / (time.perf_counter() - t0)

    rng = np.random.default_rng(0)
    one = lambda: int(rng.integers(0, 5))
    two = lambda: rng.integers(0, 5, size=2)
    mk1 = lambda: Ctf1v1Env(map_path=map_path, enemy_policy=RwPolicy(), observation_option="flattened")
    mk2 = lambda pol: CtFMvNEnv(map_path=map_path, num_blue_agents=2, num_red_agents=2, enemy_policies=pol,
                                observation_option="flattened")
    env2p = mk2(PatrolPolicy(field_map=mk1()._field_map))
    return {
        "ctf-1v1": run(mk1(), one),
        "ctf-2v2 random-walk": run(mk2(RwPolicy()), two),
        "ctf-2v2 patrol": run(env2p, two),
    }


def main():
    map_path, mode = sys.argv[1], sys.argv[2]
    if mode == "stats":
        result = stats(map_path, int(sys.argv[3]), int(sys.argv[4]))
    elif mode == "rules":
        result = rules(map_path, json.load(sys.stdin))
    elif mode == "speed":
        result = speed(map_path, int(sys.argv[3]))
    else:
        sys.exit(__doc__)
    json.dump(result, sys.stdout)


if __name__ == "__main__":
    main()
