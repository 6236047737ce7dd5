"""Tiny PixelProbe runs for the attack tests (a few seconds of training each)."""

from pixelpilot.config import config_from_dict


def probe_config(sensors=1, total=1500):
    image = {"name": "strided", "filters": [8, 16], "fc_size": 32}
    towers = {"name": "two_branch", "filters": [8, 8, 8], "fc_size": 32}  # kernels 8/4/3 need >= 36 px
    return config_from_dict(
        {
            "name": "probe",
            "env": {
                "id": "pixelpilot/PixelProbe-v0",
                "num_envs": 4,
                "vectorization": "native" if sensors == 1 else "sync",
                "kwargs": {"size": 16 if sensors == 1 else 36, "n_actions": 4, "sensors": sensors},
            },
            "network": image if sensors == 1 else towers,
            "agent": {
                "learning_starts": 200,
                "train_freq": 1,
                "target_update_interval": 200,
                "gamma": 0.0,
                "learning_rate": 1e-3,
                "batch_size": 32,
                "exploration_fraction": 0.3,
            },
            "replay": {"capacity": 2000},
            "train": {
                "total_timesteps": total,
                "log_interval": 500,
                "checkpoint_interval": 1500,
                "device": "cpu",
                "torch_threads": 1,
            },
            "eval": {"episodes": 5},
        }
    )
