#!/usr/bin/env python3
"""PyTorch baseline for `obslearn bench train --vs-pytorch`: the project's network and A2C update.

The same network as `crates/obslearn-core/src/learner/model.rs` (conv 3x3 4->16 pad 1, conv
3x3 16->32 pad 1, fc 256, optional LSTM cell, policy and value heads), the same update as
`crates/obslearn-core/src/learner/optimize.rs` (n-step returns over T steps x B envs, policy + 0.5 value - 0.01 entropy, global gradient-norm
clip 0.5, RMSProp lr 7e-4 alpha 0.99 eps 1e-5 without momentum) and the same acting loop (one
forward per step on the batch, actions sampled from the softmax, a bootstrap forward, the LSTM
state carried and reset at episode ends).

The environment is a stand-in: one-hot observations of the right shape drawn from a pool made
beforehand, rewards and episode ends at a rate like level 1's. So this times the learner only,
which favours PyTorch slightly (obslearn's figure includes its real environments).

Needs only `torch` (`pip install torch`); the tests never run it.
Prints one JSON object per configuration on stdout.
"""

import argparse
import json
import statistics
import sys
import time

import torch
from torch import nn


class ActorCritic(nn.Module):
    def __init__(self, planes, height, width, memory, hidden=256, actions=4):
        super().__init__()
        self.conv1 = nn.Conv2d(planes, 16, 3, padding=1)
        self.conv2 = nn.Conv2d(16, 32, 3, padding=1)
        self.fc = nn.Linear(32 * height * width, hidden)
        self.lstm = nn.LSTMCell(hidden, memory) if memory > 0 else None
        head = memory if memory > 0 else hidden
        self.policy = nn.Linear(head, actions)
        self.value = nn.Linear(head, 1)

    def features(self, obs):
        x = torch.relu(self.conv1(obs))
        x = torch.relu(self.conv2(x))
        return torch.relu(self.fc(x.flatten(1)))

    def heads(self, x):
        return self.policy(x), self.value(x).squeeze(1)


def train(planes, height, width, memory, batch, t_max, steps, seed, seconds=None, synced=False):
    """Env-steps/s of `steps` steps, or of as many as fit in `seconds`. `synced`: print `ready`
    after two warm-up updates and wait for a line on stdin before the timed part (obslearn's
    `bench train --side-by-side` starts both frameworks' timed parts at once that way)."""
    torch.manual_seed(seed)
    model = ActorCritic(planes, height, width, memory)
    optimizer = torch.optim.RMSprop(model.parameters(), lr=7e-4, alpha=0.99, eps=1e-5, momentum=0.0)
    pool = torch.zeros(256, batch, planes, height, width)
    cells = height * width
    for p in range(planes):
        index = torch.randint(0, cells, (256, batch))
        pool[:, :, p].view(256, batch, cells).scatter_(2, index.unsqueeze(2), 1.0)
    state = (torch.zeros(batch, memory), torch.zeros(batch, memory)) if memory > 0 else None
    tick = 0

    def env_step():
        nonlocal tick
        tick += 1
        obs = pool[tick % 256]
        done = torch.rand(batch) < 0.06
        return obs, done.float(), done

    obs = pool[0]

    def update():
        nonlocal obs, state
        observations, actions, rewards, dones = [], [], [], []
        initial = (state[0].clone(), state[1].clone()) if state is not None else None
        with torch.no_grad():
            for _ in range(t_max):
                x = model.features(obs)
                if model.lstm is not None:
                    state = model.lstm(x, state)
                    x = state[0]
                logits, _ = model.heads(x)
                action = torch.multinomial(torch.softmax(logits, 1), 1).squeeze(1)
                observations.append(obs)
                actions.append(action)
                obs, reward, done = env_step()
                rewards.append(reward)
                dones.append(done)
                if state is not None:
                    keep = (~done).float().unsqueeze(1)
                    state = (state[0] * keep, state[1] * keep)
            x = model.features(obs)
            if model.lstm is not None:
                x = model.lstm(x, state)[0]
            _, bootstrap = model.heads(x)
        returns = torch.empty(t_max, batch)
        running = bootstrap
        for t in reversed(range(t_max)):
            running = rewards[t] + 0.99 * (~dones[t]).float() * running
            returns[t] = running
        features = model.features(torch.cat(observations))
        if model.lstm is not None:
            features = features.view(t_max, batch, -1)
            h = initial
            hidden = []
            for t in range(t_max):
                if t > 0:
                    keep = (~dones[t - 1]).float().unsqueeze(1)
                    h = (h[0] * keep, h[1] * keep)
                h = model.lstm(features[t], h)
                hidden.append(h[0])
            features = torch.cat(hidden)
        logits, values = model.heads(features)
        log_probs = torch.log_softmax(logits, 1)
        entropy = -(log_probs.exp() * log_probs).sum(1).mean()
        chosen = log_probs.gather(1, torch.cat(actions).unsqueeze(1)).squeeze(1)
        returns = returns.flatten()
        advantage = returns - values.detach()
        loss = -(chosen * advantage).mean() + 0.5 * (returns - values).pow(2).mean() - 0.01 * entropy
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 0.5)
        optimizer.step()

    if synced:
        for _ in range(2):
            update()
        print("ready", flush=True)
        sys.stdin.readline()
    start = time.perf_counter()
    taken = 0
    while (taken < steps) if seconds is None else (time.perf_counter() - start < seconds):
        update()
        taken += t_max * batch
    return taken / (time.perf_counter() - start)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--steps", type=int, default=25600)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--t-max", type=int, default=20)
    parser.add_argument(
        "--shape",
        action="append",
        default=None,
        help="NAME:PLANES:HEIGHT:WIDTH, repeatable (default: global L1 and local view)",
    )
    parser.add_argument("--memory", type=int, action="append", default=None, help="0 = feed-forward")
    parser.add_argument("--seconds", type=float, default=None, help="train this long instead of --steps")
    parser.add_argument("--synced", action="store_true", help="wait for a line on stdin after printing `ready`")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    shapes = args.shape or ["global-l1:4:13:13", "local:4:7:7"]
    memories = args.memory or [0, 32]
    if args.synced and (len(shapes) != 1 or len(memories) != 1 or args.runs != 1):
        parser.error("--synced runs one shape, one memory and one run")
    for shape in shapes:
        name, planes, height, width = shape.split(":")
        for memory in memories:
            rates = [
                train(
                    int(planes),
                    int(height),
                    int(width),
                    memory,
                    args.batch,
                    args.t_max,
                    args.steps,
                    run,
                    args.seconds,
                    args.synced,
                )
                for run in range(args.runs)
            ]
            print(
                json.dumps(
                    {
                        "world": name,
                        "memory": memory,
                        "threads": args.threads,
                        "batch": args.batch,
                        "steps_per_second": statistics.median(rates),
                        "torch": torch.__version__,
                    }
                ),
                flush=True,
            )


if __name__ == "__main__":
    main()
