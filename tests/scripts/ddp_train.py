"""Run by tests/test_fisheye_estimator.py under torchrun: a tiny data-parallel lifting run.

    python -m torch.distributed.run --nproc_per_node 2 tests/scripts/ddp_train.py OUT_DIR

Each rank writes its final weights to OUT_DIR/rank<R>.pt and its losses to OUT_DIR/rank<R>.json;
rank 0 also writes the checkpoint OUT_DIR/ckpt.pt.
"""

import json
import os
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from pipeline.fisheye.checkpoint import TrainConfig
from pipeline.fisheye.mocap_pretrain import MocapPairs
from pipeline.fisheye.model import FisheyeConfig
from pipeline.fisheye.train import PooledBatches, train

out = Path(sys.argv[1])
torch.set_num_threads(1)
rank = int(os.environ["RANK"])
cfg = TrainConfig(kind="lifting", model=FisheyeConfig(backbone=18, hidden=64, calib_hidden=32), batch_size=32,
                  steps=40, lr=1e-3, seed=3)
pairs = MocapPairs("train", clips=["mocap/cmu_bvh_mb/07_01.bvh"], held_out=(), length=256, seed=5)
batches = PooledBatches(pairs.batch(range(256)), cfg.batch_size, seed=1)
result = train(cfg, batches, out=out / "ckpt.pt", progress=False)
torch.save({k: v.detach().clone() for k, v in result.model.state_dict().items()}, out / f"rank{rank}.pt")
(out / f"rank{rank}.json").write_text(json.dumps([h["total"] for h in result.history]))
