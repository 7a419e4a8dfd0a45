#!/usr/bin/env python3
"""Parking checks against highway-env 1.12.1 `parking-v0` (ENVS.md §2).

Usage (run by tests/tests/envs_interop.rs with the `parking` interop environment):
  parking.py cases      reads cases as JSON on stdin, prints each trajectory
  parking.py speed N    steps/s of parking-v0 with random actions, by hand

A case is {"seed", "steps", "actions": "random" | [[a0, a1], ...], "ego": [x, y, heading,
speed] | null, "second": null | {"state": [x, y, heading, speed], "accel": [...]}}.
After `reset(seed)` the ego state is overwritten when given; a second vehicle (highway-env's
own Vehicle class, added to the road after the ego) drives with zero steering and the given
acceleration per step, which is how the project's moving vehicle is built (§2.12).
"""
import json
import sys
import time

import gymnasium as gym
import highway_env  # noqa: F401  (registers parking-v0)
import numpy as np
from highway_env.vehicle.kinematics import Vehicle


def state(v):
    return [float(v.position[0]), float(v.position[1]), float(v.heading), float(v.speed)]


def run(case):
    env = gym.make("parking-v0").unwrapped
    obs, _ = env.reset(seed=case["seed"])
    ego = env.vehicle
    if case.get("ego") is not None:
        x, y, h, s = case["ego"]
        ego.position = np.array([x, y], dtype=np.float64)
        ego.heading = h
        ego.speed = s
    second = None
    if case.get("second") is not None:
        x, y, h, s = case["second"]["state"]
        second = Vehicle(env.road, [x, y], h, s)
        env.road.vehicles.append(second)
    rng = np.random.default_rng(case["seed"] + 1000)
    goal = env.vehicle.goal
    out = {
        "ego": state(ego),
        "goal": [float(goal.position[0]), float(goal.position[1]), float(goal.heading)],
        "second": state(second) if second is not None else None,
        "steps": [],
    }
    for t in range(case["steps"]):
        if case["actions"] == "random":
            action = rng.uniform(-1.0, 1.0, size=2).astype(np.float32)
        else:
            action = np.array(case["actions"][t], dtype=np.float32)
        if second is not None:
            second.action = {"steering": 0.0, "acceleration": float(case["second"]["accel"][t])}
        obs, reward, terminated, truncated, info = env.step(action)
        out["steps"].append({
            "action": [float(action[0]), float(action[1])],
            "ego": state(ego),
            "crashed": bool(ego.crashed),
            "second": state(second) if second is not None else None,
            "observation": [float(v) for v in obs["observation"]],
            "reward": float(reward),
            "terminated": bool(terminated),
            "truncated": bool(truncated),
            "is_success": bool(info["is_success"]),
        })
        if terminated or truncated:
            break
    return out


def speed(steps):
    env = gym.make("parking-v0")
    env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    return {"parking-v0": steps / (time.perf_counter() - t0)}


def main():
    if len(sys.argv) >= 2 and sys.argv[1] == "cases":
        json.dump([run(c) for c in json.load(sys.stdin)], sys.stdout)
    elif len(sys.argv) >= 3 and sys.argv[1] == "speed":
        json.dump(speed(int(sys.argv[2])), sys.stdout)
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main()
