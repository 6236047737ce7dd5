"""Issue 44's goals: what episode videos add to an evaluation, and serve's decision-to-wire latency.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_rigs.py [--only videos|task|serve]

- Video: the same seeded evaluation of each world's default config and network (random weights: the
  frames, not the weights, cost the time) played without and with video, in turns (plain, video,
  plain, video), the faster of each kept: every episode recorded (the cost per recorded step), and
  the config's ``eval.episodes`` with the first ``eval.video_episodes`` recorded (``evaluate --video 2``);
  and the illumination task's own evaluation without and with the videos its report records while it
  plays (what ``pixelpilot run illumination`` pays for them). Goal: video adds <= 15 %.
- Serve: the illumination and the drone network exported to ONNX with the world's actuator, fed the
  frames of a recorded clip (the world's own observations, scaled to 320 px as a camera gives them),
  pinned to one core, sending to a local peer on 127.0.0.1 (a daliserver bridge for the lamps, a
  MAVLink vehicle for the drone). ``wire_ms`` is serve's own figure: from the frame read to the
  bytes handed to the bus (DALI: the bridge's reply received). Goals: <= 5 ms lamps, <= 10 ms drone.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import cv2  # noqa: E402
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import onnx  # noqa: E402
import torch  # noqa: E402

import pixelpilot.core.gl  # noqa: E402,F401  (before mujoco)
from pixelpilot.agents.dqn import DQNLearner  # noqa: E402
from pixelpilot.config import load_config  # noqa: E402
from pixelpilot.core.actuators import action_names, declared_actuator  # noqa: E402
from pixelpilot.deploy.dali import DaliSender  # noqa: E402
from pixelpilot.deploy.onnx import _export, _Positional, observation_spec  # noqa: E402
from pixelpilot.deploy.peers import DaliBridge, Vehicle  # noqa: E402
from pixelpilot.deploy.serve import serve  # noqa: E402
from pixelpilot.envs import make_env  # noqa: E402
from pixelpilot.evaluation.evaluate import run_episodes  # noqa: E402
from pixelpilot.evaluation.policy import Policy  # noqa: E402
from pixelpilot.evaluation.record import PANEL_HEIGHT, VideoRequest  # noqa: E402
from pixelpilot.models import build_q_network  # noqa: E402
from pixelpilot.tasks.illumination import _evaluate_all  # noqa: E402
from pixelpilot.tasks.illumination import training_config as illumination_training_config  # noqa: E402
from pixelpilot.tasks.illumination.config import IlluminationTaskConfig  # noqa: E402
from pixelpilot.tasks.illumination.data import training_data  # noqa: E402
from pixelpilot.training.loop import train  # noqa: E402
from pixelpilot.worlds.active_shooting.kinematics import STAY  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# (world, config, env kwargs for the bench, episodes all recorded, the action held or None): illumination's
# network on the task's 32 px images (its episodes are 500 steps); the drone's on its camera, face view and
# rangefinder, holding its position (STAY) after each forward pass, so that every episode plays its full
# 200 steps (random weights fly into a bound within ~2-8 steps, and a video's per-episode costs, an
# ffmpeg started and finished, then outweigh its frames)
WORLDS = [("illumination", "illumination.yaml", {"resolution": 32}, 2, None),
          ("active-shooting", "active-shooting.yaml", {}, 4, STAY)]
VIDEO_EPISODES = 2  # the recorded episodes of the second row: eval.video_episodes' default


def _cfg(name: str, extra: dict):
    cfg = load_config(ROOT / "configs" / name)
    env = cfg.env.model_copy(update={"kwargs": {**cfg.env.kwargs, **extra},
                                     "eval_kwargs": {**cfg.env.eval_kwargs, **extra}})
    return cfg.model_copy(update={"env": env})


class Holding(Policy):
    """The network's forward pass (its cost stays in the evaluation), then ``action`` for every env."""

    def __init__(self, policy: Policy, action: int):
        super().__init__(policy.learner, policy.config, policy.step)
        self.action = action

    def act(self, obs, epsilon: float = 0.0, rng=None) -> np.ndarray:
        return np.full_like(super().act(obs, epsilon, rng), self.action)


def _policy(cfg, hold: int | None = None) -> Policy:
    env = make_env(cfg.env, evaluation=True)
    try:
        learner = DQNLearner(env.observation_space, env.action_space, cfg.agent, cfg.network, torch.device("cpu"))
    finally:
        env.close()
    learner.q.eval()
    policy = Policy(learner, cfg, 0)
    return policy if hold is None else Holding(policy, hold)


def video_overhead(name: str, config: str, extra: dict, episodes: int | None, hold: int | None,
                   recorded: int | None = None) -> dict:
    """``episodes`` (None: the config's eval.episodes) played without and with the first ``recorded``
    (None: all) as videos."""
    cfg = _cfg(config, extra)
    episodes = episodes or cfg.eval.episodes
    recorded = recorded or episodes
    policy = _policy(cfg, hold)
    run_episodes(policy, cfg, 1, cfg.eval.seed)  # warm-up: caches, lazy imports
    plain, video, load = [], [], []
    cpu = {"plain": [], "video": []}  # (this process, its children: the worker and its ffmpegs) per run
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(2):
            t, c = time.perf_counter(), _cpu_split()
            m = run_episodes(policy, cfg, episodes, cfg.eval.seed)
            plain.append(time.perf_counter() - t)
            cpu["plain"].append(np.subtract(_cpu_split(), c))
            t, c = time.perf_counter(), _cpu_split()
            mv = run_episodes(policy, cfg, episodes, cfg.eval.seed, video=recorded, video_dir=Path(tmp) / str(i))
            video.append(time.perf_counter() - t)
            cpu["video"].append(np.subtract(_cpu_split(), c))
            assert mv["returns"] == m["returns"]  # recording does not change the episodes
            load.append(os.getloadavg()[0])
        steps = int(sum(v["frames"] for v in mv["videos"]))
        size = cv2.VideoCapture(str(Path(tmp) / "1" / mv["videos"][0]["mp4"]))
        wh = (int(size.get(cv2.CAP_PROP_FRAME_WIDTH)), int(size.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        size.release()
    own_plain = min(c[0] for c in cpu["plain"])
    own_video, children = min(c[0] for c in cpu["video"]), min(c[1] for c in cpu["video"])
    return {"world": name, "episodes": episodes, "recorded": recorded, "steps": steps, "size": wh,
            "load": (min(load), max(load)), "plain_s": min(plain),
            "video_s": min(video), "added": min(video) / min(plain) - 1.0,
            "cpu_added": (own_video + children) / own_plain - 1.0,
            # per recorded frame: what the evaluating process pays, and what the worker and ffmpeg pay
            "own_ms": 1e3 * (own_video - own_plain) / steps, "worker_ms": 1e3 * children / steps,
            "step_ms": 1e3 * own_plain / (m["mean_length"] * episodes)}


def task_overhead() -> dict:
    """The illumination task's own evaluation (the paper's protocol: the DQN and four baselines on the
    test and unseen vehicles, 2000 steps each, random weights) without and with the
    ``eval.video_episodes`` videos its report records (``VideoRequest``, handed to the evaluation by
    ``run_task``: the DQN's first sequences, recorded as they are played, the wait for the files
    included): what ``pixelpilot run illumination`` pays for its videos. Renders the task's studio data
    first where it is not cached (not timed)."""
    cfg = load_config(ROOT / "configs" / "illumination.yaml")
    task = IlluminationTaskConfig(**cfg.task)
    train_cfg = illumination_training_config(cfg, task)
    policy = _policy(train_cfg)
    manifests, quality, data = training_data(train_cfg, task)
    quiet = lambda *a: None  # noqa: E731
    # warm-up, a short protocol: the first run in a process costs far more CPU than the next (lazy imports, caches)
    short = task.model_copy(update={"eval_iterations": 60, "feedback_tune_iterations": 20, "eval_abrupt_interval": 20})
    _evaluate_all(short, manifests, quality, data, policy, quiet)
    plain, video, cpu_plain, cpu_video, load = [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(2):  # in turns, with video first, the faster of each kept (as the rows above)
            t, c = time.perf_counter(), _cpu_split()
            request = VideoRequest(train_cfg.eval.video_episodes, Path(tmp) / str(i))
            video_m, _, _ = _evaluate_all(task, manifests, quality, data, policy, quiet, request.recorder)
            videos = request.finish()
            video.append(time.perf_counter() - t)
            cpu_video.append(sum(np.subtract(_cpu_split(), c)))
            t, c = time.perf_counter(), _cpu_split()
            plain_m, _, _ = _evaluate_all(task, manifests, quality, data, policy, quiet)
            plain.append(time.perf_counter() - t)
            cpu_plain.append(sum(np.subtract(_cpu_split(), c)))
            load.append(os.getloadavg()[0])
            assert json.dumps(video_m, sort_keys=True) == json.dumps(plain_m, sort_keys=True)  # the same figures
        cap = cv2.VideoCapture(str(Path(tmp) / "1" / videos[0]["mp4"]))
        wh = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        cap.release()
    plain, video, cpu_plain, cpu_video = min(plain), min(video), min(cpu_plain), min(cpu_video)
    return {"size": wh, "plain_s": plain, "video_s": video, "added": video / plain - 1.0,
            "cpu_added": cpu_video / cpu_plain - 1.0, "recorded": len(videos),
            "steps": sum(v["frames"] for v in videos), "load": (min(load), max(load))}


def command_overhead() -> dict:
    """What a user waits for: ``pixelpilot evaluate --run RUN`` without and with ``--video 2``, each a
    process of its own (start-up, the run's checkpoint loaded, the envs made, the config's eval.episodes
    played, the files written), in turns, the faster of two each. RUN: illumination's world config at the
    bench's 32 px, trained 64 steps (random weights, as above; not timed)."""
    cfg = _cfg("illumination.yaml", {"resolution": 32})
    cfg = cfg.model_copy(update={"train": cfg.train.model_copy(update={"total_timesteps": 64}),
                                 "agent": cfg.agent.model_copy(update={"learning_starts": 1000}),
                                 "eval": cfg.eval.model_copy(update={"interval": 0})})
    plain, video, load = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        train(cfg, run, quiet=True)
        argv = [sys.executable, "-m", "pixelpilot.cli", "evaluate", "--run", str(run), "--force"]
        for _ in range(2):
            for times, extra in ((plain, []), (video, ["--video", str(VIDEO_EPISODES)])):
                t = time.perf_counter()
                subprocess.run(argv + extra, check=True, capture_output=True)
                times.append(time.perf_counter() - t)
            load.append(os.getloadavg()[0])
        frames = sum(v["frames"] for v in json.loads((run / "metrics.json").read_text())["videos"])
    return {"episodes": cfg.eval.episodes, "recorded": VIDEO_EPISODES, "steps": frames, "plain_s": min(plain),
            "video_s": min(video), "added": min(video) / min(plain) - 1.0, "load": (min(load), max(load))}


def _cpu_split() -> tuple[float, float]:
    """CPU seconds of this process, and of its finished children (the frame worker, with its ffmpegs)."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime, c.ru_utime + c.ru_stime


def _clip(env: gym.Env, path: Path, frames: int = 300) -> Path:
    """A recorded clip of the world's own observations (random actions), 320 px as a camera gives them."""
    rng = np.random.default_rng(0)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (320, 320))
    obs, _ = env.reset(seed=0)
    for _ in range(frames):
        img = obs["frame"] if isinstance(obs, dict) else obs
        writer.write(cv2.cvtColor(cv2.resize(img.transpose(1, 2, 0), (320, 320)), cv2.COLOR_RGB2BGR))
        obs, _, term, trunc, _ = env.step(int(rng.integers(env.action_space.n)))
        if term or trunc:
            obs, _ = env.reset()
    writer.release()
    return path


def _model(cfg, env: gym.Env, shape: tuple[int, ...], path: Path) -> Path:
    """The config's network (random weights) on one camera image, exported with the world's actuator."""
    space = gym.spaces.Box(0, 255, shape, np.uint8)
    network = cfg.network.model_copy(update={"encoders": {}})  # the camera alone (serve reads one camera)
    net = build_q_network(space, env.action_space, network, dueling=cfg.agent.dueling).eval()
    spec = observation_spec(space)
    sample = (torch.zeros([1, *shape], dtype=torch.uint8),)
    proto = onnx.load_from_string(_export(_Positional(net, None).eval(), sample, ["obs"],
                                          {"obs": {0: "batch"}, "q": {0: "batch"}}))
    meta = {"observation": spec, "action_names": action_names(env), "actuator": declared_actuator(env).spec()}
    for k, v in meta.items():
        e = proto.metadata_props.add()
        e.key, e.value = f"pixelpilot.{k}", json.dumps(v)
    path.write_bytes(proto.SerializeToString())
    return path


def serve_latency(name: str, config: str, extra: dict, tmp: Path) -> dict:
    cfg = _cfg(config, extra)
    env = make_env(cfg.env, evaluation=True)
    try:
        space = env.observation_space
        frame = space["frame"] if isinstance(space, gym.spaces.Dict) else space
        clip = _clip(env, tmp / f"{name}.avi")
        model = _model(cfg, env.unwrapped, frame.shape, tmp / f"{name}.onnx")
    finally:
        env.close()
    lines: list[str] = []
    cpus = os.sched_getaffinity(0)
    if name != "illumination":
        # the vehicle in a process of its own, started before serve is pinned: a peer thread in serve's
        # process would hold the GIL that serve's sends wait for (up to the 5 ms switch interval)
        ctx = mp.get_context("spawn")
        ports, counts, stop = ctx.Queue(), ctx.Queue(), ctx.Event()
        proc = ctx.Process(target=_vehicle, args=(ports, counts, stop), daemon=True)
        proc.start()
        vehicle_port = ports.get(timeout=60)
    os.sched_setaffinity(0, {min(cpus)})  # one core, as the controller's board
    try:
        changed = None
        if name == "illumination":
            peer = DaliBridge(present=(1, 2))
            serve(model, str(clip), send=f"dali://127.0.0.1:{peer.port}", lamps="1,2", say=lines.append)
            sent = sum(1 for c in peer.commands if type(c).__name__ == "DAPC")
            changed = _dapc_pair_ms()
            peer.close()
        else:
            serve(model, str(clip), send=f"mavlink+udp://127.0.0.1:{vehicle_port}", say=lines.append)
            time.sleep(0.1)
    finally:
        os.sched_setaffinity(0, cpus)
    if name != "illumination":
        stop.set()
        sent = counts.get(timeout=10)
        proc.join(timeout=10)
    d = [json.loads(x) for x in lines][20:]  # the first 20 decisions warm onnxruntime up
    wire, ms = np.array([x["wire_ms"] for x in d]), np.array([x["ms"] for x in d])
    out = {"world": name, "frames": len(d), "sent": sent, "decide_ms": float(np.median(ms)),
           "wire_ms": float(np.median(wire)), "wire_p95": float(np.percentile(wire, 95)),
           "shape": "x".join(map(str, frame.shape)), "network": cfg.network.name}
    if changed is not None:  # a decision that moves both lamps: the decision plus two DAPC round trips
        out["changed_ms"] = out["decide_ms"] + changed
    return out


def _vehicle(ports, counts, stop) -> None:
    # on the controller the autopilot is another machine; here, at the lowest priority, its wake-up on each
    # datagram (done in the sender's sendto on loopback) does not preempt serve on a loaded machine
    os.nice(19)
    v = Vehicle(mode=4)
    ports.put(v.port)
    stop.wait()
    v.close()
    counts.put(len(v.setpoints))


def _dapc_pair_ms(n: int = 200) -> float:
    """Median ms of one command that changes both lamps (two DAPC, each waiting for the bridge's reply):
    random weights keep choosing one action, so the clip alone moves the lamps only until the ladder's end."""
    peer = DaliBridge(present=(1, 2))
    sender = DaliSender(f"dali://127.0.0.1:{peer.port}", "1,2")
    times = []
    for i in range(n + 20):
        t = time.perf_counter()
        sender.send({"lamp1": 100 + i % 2, "lamp2": 50 + i % 2})
        times.append(time.perf_counter() - t)
    sender.close()
    peer.close()
    return float(np.median(times[20:]) * 1e3)


PARTS = ("videos", "command", "task", "serve")


def main(parts: tuple[str, ...] = PARTS) -> str:
    """The section's text; ``parts`` (of :data:`PARTS`) measures only those rows (the others are left out)."""
    torch.set_num_threads(1)
    rows = []
    for world in WORLDS if "videos" in parts else ():
        for r in (video_overhead(*world), video_overhead(*world[:3], None, world[4], VIDEO_EPISODES)):
            print(r, flush=True)
            rows.append(f"| {r['world']}: evaluate | {r['episodes']} | {r['recorded']} | {r['steps']} | "
                        f"{r['size'][0]}x{r['size'][1]} | {r['plain_s']:.2f} | {r['video_s']:.2f} | "
                        f"{100 * r['added']:+.0f} % | {100 * r['cpu_added']:+.0f} % | {r['step_ms']:.2f} | "
                        f"{r['own_ms']:.2f} | {r['worker_ms']:.2f} | "
                        f"{r['load'][0]:.0f}-{r['load'][1]:.0f} | {'met' if r['added'] <= 0.15 else 'NOT met'} |")
    for r in [command_overhead()] if "command" in parts else []:
        print(r, flush=True)
        rows.append(f"| illumination: the `pixelpilot evaluate` command, end to end | {r['episodes']} | {r['recorded']} | "
                    f"{r['steps']} | as above | {r['plain_s']:.2f} | {r['video_s']:.2f} | {100 * r['added']:+.0f} % | - | - | "
                    f"- | - | {r['load'][0]:.0f}-{r['load'][1]:.0f} | {'met' if r['added'] <= 0.15 else 'NOT met'} |")
    for r in [task_overhead()] if "task" in parts else []:
        print(r, flush=True)
        rows.append(f"| illumination: the task's evaluation, recording its report's videos | protocol | "
                    f"{r['recorded']} | {r['steps']} | {r['size'][0]}x{r['size'][1]} | {r['plain_s']:.2f} | {r['video_s']:.2f} | "
                    f"{100 * r['added']:+.0f} % | {100 * r['cpu_added']:+.0f} % | - | - | - | "
                    f"{r['load'][0]:.0f}-{r['load'][1]:.0f} | {'met' if r['added'] <= 0.15 else 'NOT met'} |")
    lat = []
    with tempfile.TemporaryDirectory() as tmp:
        serve = [("illumination", "illumination.yaml", {"resolution": 32}, 5.0),
                 ("active-shooting", "active-shooting.yaml", {}, 10.0)]
        for name, config, extra, goal in serve if "serve" in parts else []:
            r = serve_latency(name, config, extra, Path(tmp))
            print(r, flush=True)
            worst = max(r["wire_p95"], r.get("changed_ms", 0.0))
            lat.append(f"| {r['world']} | `{r['network']}` {r['shape']} | {r['frames']} | {r['sent']} | "
                       f"{r['decide_ms']:.2f} | {r['wire_ms']:.2f} | {r['wire_p95']:.2f} | "
                       f"{r['changed_ms']:.2f} |" if "changed_ms" in r else
                       f"| {r['world']} | `{r['network']}` {r['shape']} | {r['frames']} | {r['sent']} | "
                       f"{r['decide_ms']:.2f} | {r['wire_ms']:.2f} | {r['wire_p95']:.2f} | every decision sends |")
            lat[-1] += f" <= {goal:g} ms: {'met' if worst <= goal else 'NOT met'} |"
    return "\n".join([
        "Episode videos: each world's default config (random weights; the drone holds its position after each "
        "forward pass, so its episodes play their full 200 steps), the same seeded evaluation (`run_episodes`, what "
        "`evaluate` plays) without and with video, in turns, the faster of two each: every episode recorded, then the "
        f"config's eval.episodes with the first {VIDEO_EPISODES} recorded (`evaluate --video {VIDEO_EPISODES}`). The "
        "command row times what a user waits for: `pixelpilot evaluate --run RUN` and the same with "
        f"`--video {VIDEO_EPISODES}`, a process each (start-up, checkpoint, envs, the episodes, the files), on a "
        "64-step illumination run at 32 px. The last row is what `pixelpilot run illumination` pays: the task's own evaluation (the paper's protocol, the DQN "
        "and four baselines on six vehicles, 2000 steps each), with and without the "
        f"{VIDEO_EPISODES} videos its report records (the DQN's first {VIDEO_EPISODES} sequences, recorded as the "
        "protocol plays them, the wait for the files included; its metrics checked identical), in turns after a "
        "short warm-up protocol, the faster of two each. "
        f"Panels {PANEL_HEIGHT} px high; a view that is one of the sensors pixel for pixel (illumination) shown once; "
        "the frames drawn in a worker process (pixelpilot.reporting.video.FrameWorker, handed batches of up to 256 kB) "
        "and encoded by one ffmpeg per video (imageio-ffmpeg's; libx264 ultrafast, CRF 23, one thread; the GIF by "
        "a second ffmpeg fed its 60 frames); one torch thread. CPU: this process and its children (the worker and its "
        "ffmpegs); step: the evaluating process's CPU per env step without video; per frame: the CPU video adds to the "
        "evaluating process, and the worker's and ffmpeg's. Load: the 1-minute load average after each run (2 cores). "
        "Command: `.venv/bin/python benchmarks/bench_rigs.py`.", "",
        "| world: what is timed | episodes | recorded | frames | video size | evaluation s | with video s | "
        "added (wall) | added (CPU) | step CPU ms | rollout CPU ms / frame | worker + ffmpeg CPU ms / frame | load | "
        "goal <= 15 % (wall) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|", *rows, "",
        "serve, decision to wire: a recorded clip of the world's observations (320 px, MJPG), one core "
        "(sched_setaffinity), onnxruntime one thread, the peer on 127.0.0.1 (DALI: a daliserver-protocol bridge, "
        "each DAPC waits for its reply; MAVLink: a vehicle in GUIDED, in a process of its own). Median over the clip after 20 warm-up "
        "frames; wire = frame read to bytes on the socket. Random weights choose one action on every frame, so the "
        "lamps stop at the ladder's end after a few decisions; 'both lamps change' adds the median of 200 commands "
        "that change both lamps (two DAPC round trips) to the median decision. The goal is checked on the larger of "
        "p95 and that.", "",
        "| world | network, input | frames | commands on the wire | decide ms | wire ms (median) | wire ms (p95) | "
        "both lamps change ms | goal |",
        "|---|---|---|---|---|---|---|---|---|", *lat,
    ])


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=PARTS, default=list(PARTS),
                    help="measure only these parts: the video rows, the command's row, the task's row, serve's latency")
    print(main(tuple(ap.parse_args().only)))
