# Headline figures: the README's tasks table and the task pages show these (docs/figures.py renders them
# and checks which are stale: make figures). Each is a mean over seeds; per_seed holds every seed's own.
# commit: the code the runs trained and evaluated on; depends: the paths whose change makes it stale.
# Every figure here is a DQN's: PQN's own modules (agents/pqn.py, training/pqn.py, training/device_rollout.py,
# run only where agent.algo is pqn: tests/test_figures.py checks the configs) are left out of its depends,
# as is the video recorder.
- id: illumination.in_zone_test
  task: illumination
  what: in-zone fraction, test images
  per_seed: {0: 0.9695, 1: 0.9695, 2: 0.9695}
  goal: ">= 0.95"
  paper: "back in the zone ~10 steps after a change (Fig. 9); no in-zone rate"
  digits: 4
  readme: true
  command: ".venv/bin/pixelpilot run illumination --out DIR --seed SEED"
  machine: "AMD EPYC (x86_64), 2 cores, torch kernels AVX512 (flags: sse4_2 avx avx2 fma f16c avx512f avx512bw avx512vl avx512_vnni avx512_bf16), Python 3.11.7, torch 2.14.1+cu130, numpy 2.4.6; the three seeds side by side with other work, load average 9-13; the same figures as on the AVX2 host at 960b87b (best picked at 55k / 35k / 35k here, 55k x3 there)"
  commit: "8774817083d41a575520e7209b6884c18a365a80"
  date: "2026-12-25"
  depends: &illumination [src/pixelpilot/worlds/illumination, src/pixelpilot/tasks/illumination,
                          src/pixelpilot/training, src/pixelpilot/agents, src/pixelpilot/replay,
                          src/pixelpilot/models, src/pixelpilot/evaluation, configs/illumination.yaml,
                          ":(exclude)src/pixelpilot/evaluation/record.py",
                          ":(exclude)src/pixelpilot/training/pqn.py", ":(exclude)src/pixelpilot/training/device_rollout.py",
                          ":(exclude)src/pixelpilot/agents/pqn.py"]
- id: illumination.in_zone_unseen
  task: illumination
  what: in-zone fraction, unseen vehicles
  per_seed: {0: 0.97617, 1: 0.97617, 2: 0.97617}
  goal: ">= 0.90"
  digits: 3
  command: ".venv/bin/pixelpilot run illumination --out DIR --seed SEED"
  machine: "AMD EPYC (x86_64), 2 cores, torch kernels AVX512 (flags: sse4_2 avx avx2 fma f16c avx512f avx512bw avx512vl avx512_vnni avx512_bf16), Python 3.11.7, torch 2.14.1+cu130, numpy 2.4.6; the three seeds side by side with other work, load average 9-13; the same figures as on the AVX2 host at 960b87b (best picked at 55k / 35k / 35k here, 55k x3 there)"
  commit: "8774817083d41a575520e7209b6884c18a365a80"
  date: "2026-12-25"
  depends: *illumination
- id: illumination.recovery_ratio
  task: illumination
  what: recovery ratio, test images (1.0 = the fewest steps possible)
  per_seed: {0: 1.0, 1: 1.0, 2: 1.0}
  goal: "<= 1.2"
  digits: 2
  command: ".venv/bin/pixelpilot run illumination --out DIR --seed SEED"
  machine: "AMD EPYC (x86_64), 2 cores, torch kernels AVX512 (flags: sse4_2 avx avx2 fma f16c avx512f avx512bw avx512vl avx512_vnni avx512_bf16), Python 3.11.7, torch 2.14.1+cu130, numpy 2.4.6; the three seeds side by side with other work, load average 9-13; the same figures as on the AVX2 host at 960b87b (best picked at 55k / 35k / 35k here, 55k x3 there)"
  commit: "8774817083d41a575520e7209b6884c18a365a80"
  date: "2026-12-25"
  depends: *illumination
- id: active_shooting.distance_error_test
  task: active-shooting
  what: mean distance error (m) on unseen people, the detected face view (500 episodes, the confirmed pick)
  per_seed: {0: 0.17201, 1: 0.16964, 2: 0.16484}
  paper: "0.164 m (Table 2, its own test people)"
  digits: 3
  readme: true
  command: ".venv/bin/pixelpilot run active-shooting --out DIR --seed SEED"
  machine: "AMD EPYC (x86_64), 2 cores, Python 3.11.7, torch 2.14.1+cu130, numpy 2.4.6; the AVX512 host (flags: ... avx512f avx512bw avx512vl avx512_vnni avx512_bf16), the three seeds trained and evaluated side by side at 9bf352b, load 7-9; every figure the same to the last bit as at d6497ac (seeds 1-2 there on this host; seed 0 trained at 5b62b71 on the AVX2 host, flags sse4_2 avx avx2 fma f16c); 500 test episodes each, the pick confirmed on 100 fresh episodes (eval.confirm_episodes)"
  commit: "9bf352b588ac4c21bda99807e52bd8904a03667d"
  date: "2026-12-25"
  depends: &active_shooting [src/pixelpilot/worlds/active_shooting, src/pixelpilot/tasks/active_shooting,
                             src/pixelpilot/tasks/pick.py, src/pixelpilot/training, src/pixelpilot/agents,
                             src/pixelpilot/replay, src/pixelpilot/models, src/pixelpilot/evaluation,
                             configs/active-shooting.yaml, ":(exclude)src/pixelpilot/evaluation/record.py",
                          ":(exclude)src/pixelpilot/training/pqn.py", ":(exclude)src/pixelpilot/training/device_rollout.py",
                          ":(exclude)src/pixelpilot/agents/pqn.py"]
- id: active_shooting.vs_stay
  task: active-shooting
  what: distance error / staying put's (0.614 m) on the same unseen people (each seed <= 0.32x too)
  per_seed: {0: 0.27998, 1: 0.27612, 2: 0.26830}
  goal: "<= 0.3"
  digits: 3
  command: ".venv/bin/pixelpilot run active-shooting --out DIR --seed SEED"
  machine: "AMD EPYC (x86_64), 2 cores, Python 3.11.7, torch 2.14.1+cu130, numpy 2.4.6; the AVX512 host (flags: ... avx512f avx512bw avx512vl avx512_vnni avx512_bf16), the three seeds trained and evaluated side by side at 9bf352b, load 7-9; every figure the same to the last bit as at d6497ac (seeds 1-2 there on this host; seed 0 trained at 5b62b71 on the AVX2 host, flags sse4_2 avx avx2 fma f16c); 500 test episodes each, the pick confirmed on 100 fresh episodes (eval.confirm_episodes)"
  commit: "9bf352b588ac4c21bda99807e52bd8904a03667d"
  date: "2026-12-25"
  depends: *active_shooting
- id: navigation.success_test
  task: navigation
  what: success rate on held-out test layouts (300 episodes, best checkpoint)
  per_seed: {0: 0.95667, 1: 0.96667, 2: 0.96}
  goal: ">= 0.95"
  paper: "none given (paper 001 reports mean rewards, Table 2)"
  digits: 3
  readme: true
  command: ".venv/bin/pixelpilot run navigation --out DIR --seed SEED"
  machine: "AMD EPYC (x86_64), 2 cores, torch kernels AVX512 (flags: sse4_2 avx avx2 fma f16c avx512f avx512bw avx512vl avx512_vnni avx512_bf16), Python 3.11.7, torch 2.14.1+cu130, numpy 2.4.6; the three seeds side by side with a driving run, load average 7-8; training 2,330-2,430 s; the same figures, bests (55k / 70k / 75k) and mean rewards as on the AVX2 host at 954d01a"
  commit: "4d59a961e9f6f48c28455bd2cb70aab4bb69bc0e"
  date: "2026-12-25"
  depends: &navigation [src/pixelpilot/worlds/navigation, src/pixelpilot/tasks/navigation,
                        src/pixelpilot/training, src/pixelpilot/agents, src/pixelpilot/replay,
                        src/pixelpilot/models, src/pixelpilot/evaluation, configs/navigation.yaml,
                        ":(exclude)src/pixelpilot/evaluation/record.py",
                          ":(exclude)src/pixelpilot/training/pqn.py", ":(exclude)src/pixelpilot/training/device_rollout.py",
                          ":(exclude)src/pixelpilot/agents/pqn.py"]
- id: navigation.collision_test
  task: navigation
  what: collision rate on held-out test layouts (the failures are timeouts, 0.033-0.043)
  per_seed: {0: 0.0, 1: 0.0, 2: 0.0}
  digits: 3
  command: ".venv/bin/pixelpilot run navigation --out DIR --seed SEED"
  machine: "AMD EPYC (x86_64), 2 cores, torch kernels AVX512 (flags: sse4_2 avx avx2 fma f16c avx512f avx512bw avx512vl avx512_vnni avx512_bf16), Python 3.11.7, torch 2.14.1+cu130, numpy 2.4.6; the three seeds side by side with a driving run, load average 7-8; training 2,330-2,430 s; the same figures, bests (55k / 70k / 75k) and mean rewards as on the AVX2 host at 954d01a"
  commit: "4d59a961e9f6f48c28455bd2cb70aab4bb69bc0e"
  date: "2026-12-25"
  depends: *navigation
- id: robot.detection_recall
  task: robot
  what: detection recall@0.5 on held-out folds, objects >= 6 px (precision 0.966 beside it); 5-fold CV
  per_seed: {0: 0.94569, 1: 0.94569, 2: 0.94569}
  goal: ">= 0.90 (and precision >= 0.90)"
  paper: "93.1 % detection accuracy (Table 1, 91.9-94.0 by fold)"
  digits: 3
  readme: true
  command: ".venv/bin/pixelpilot run robot --out DIR --seed SEED"
  machine: "AMD EPYC (x86_64), 2 cores, torch kernels AVX512 (flags: sse4_2 avx avx2 fma f16c avx512f avx512bw avx512vl avx512_vnni avx512_bf16), Python 3.11.7, torch 2.14.1+cu130, numpy 2.4.6; seeds 1-2 side by side at 79d385d (load 4-6; 5,413 s and 5,452 s end to end), seed 0 after them with their data set and fold detectors copied into its folder (both are seeded by the fold, not the run: seeds 1 and 2 rendered and trained them bit for bit the same), so the three seeds share one detector per fold and differ in the DQN"
  commit: "79d385d772819b5046297bc55f58c167a9e0d61f"
  date: "2026-12-25"
  depends: &robot [src/pixelpilot/worlds/robot, src/pixelpilot/tasks/robot, src/pixelpilot/perception,
                   src/pixelpilot/worlds/driving, ":(exclude)src/pixelpilot/worlds/driving/env.py",
                   ":(exclude)src/pixelpilot/worlds/driving/baselines.py",
                   ":(exclude)src/pixelpilot/worlds/driving/actuator.py",
                   src/pixelpilot/training, src/pixelpilot/agents, src/pixelpilot/replay,
                   src/pixelpilot/models, src/pixelpilot/evaluation, configs/robot.yaml,
                   ":(exclude)src/pixelpilot/evaluation/record.py",
                   ":(exclude)src/pixelpilot/training/pqn.py", ":(exclude)src/pixelpilot/training/device_rollout.py",
                   ":(exclude)src/pixelpilot/agents/pqn.py"]
- id: robot.hazard_collision_rate
  task: robot
  what: share of the 49 cut-in / hard-braking episodes (each fold's detector in the loop) that end in a collision
  per_seed: {0: 0.0, 1: 0.04082, 2: 0.0}
  goal: "<= 0.05"
  digits: 3
  command: ".venv/bin/pixelpilot run robot --out DIR --seed SEED"
  machine: "AMD EPYC (x86_64), 2 cores, torch kernels AVX512 (flags: sse4_2 avx avx2 fma f16c avx512f avx512bw avx512vl avx512_vnni avx512_bf16), Python 3.11.7, torch 2.14.1+cu130, numpy 2.4.6; as robot.detection_recall (seed 1: 2 of 49, seeds 0 and 2: 0 of 49)"
  commit: "79d385d772819b5046297bc55f58c167a9e0d61f"
  date: "2026-12-25"
  depends: *robot
- id: robot.loop_fps
  task: robot
  what: perception + decision loop, frames per second with Faster R-CNN in it, one thread, on loaded cores
  per_seed: {0: 24.53, 1: 22.17, 2: 21.33}
  goal: ">= 10"
  paper: "5-10 FPS (Colab GPU)"
  digits: 1
  command: ".venv/bin/pixelpilot run robot --out DIR --seed SEED"
  machine: "AMD EPYC (x86_64), 2 cores, torch kernels AVX512 (flags: sse4_2 avx avx2 fma f16c avx512f avx512bw avx512vl avx512_vnni avx512_bf16), Python 3.11.7, torch 2.14.1+cu130, numpy 2.4.6; as robot.detection_recall; a clock figure: it moves with the load (4-6 for seeds 1-2, 2-5 for seed 0)"
  commit: "79d385d772819b5046297bc55f58c167a9e0d61f"
  date: "2026-12-25"
  depends: *robot
- id: atari.breakout_score_1m
  task: atari
  what: "PQN's Breakout score after 1M env steps (4M frames): 10 whole games, sticky actions, up to 30 no-ops, epsilon 0.01"
  per_seed: {0: 17.9, 1: 15.0, 2: 22.4}
  goal: ">= 15 within 1M env steps and 60 min"
  paper: "no paper; the published human score 30.5, random 1.7 (tasks/atari/scores.json)"
  digits: 1
  readme: true
  command: ".venv/bin/pixelpilot run atari --set train.total_timesteps=1000000 --out DIR --seed SEED"
  machine: "AMD EPYC (x86_64), 2 cores, torch kernels AVX512 (flags: sse4_2 avx avx2 fma f16c avx512f avx512bw avx512vl avx512_vnni avx512_bf16), Python 3.11.7, torch 2.14.1+cu130, numpy 2.4.6; bfloat16 forwards (agent.precision auto); seeds 1 and 2 side by side, seed 0 beside the test suite and a Pong run, load 2-3; training 2,591 / 2,733 / 2,696 s"
  commit: "de5f055041da2a2c79aa2fd6c3c49058b725b241"
  date: "2026-12-25"
  depends: [src/pixelpilot/tasks/atari, src/pixelpilot/envs, src/pixelpilot/training, src/pixelpilot/agents,
            src/pixelpilot/models, src/pixelpilot/evaluation, configs/atari-pqn.yaml,
            ":(exclude)src/pixelpilot/evaluation/record.py"]
