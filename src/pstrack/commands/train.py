"""``pstrack train``: train the point-supervised detector (``--arch dense``, default) or the
query-based MOTIP arm (``--arch motip``, e.g. with ``--config configs/motip_tiny.yaml``)
or the autoregressive AR-MOT arm (``--arch armot``, ``configs/armot_tiny.yaml``) into a run folder.

The work is done by :func:`pstrack.train.train` with a :class:`pstrack.train.TrainConfig`
(defaults, then ``--config`` YAML, then flags); see :mod:`pstrack.train.loop` for the run
folder's files. Rerunning the same command after an interruption continues the run (its
``fingerprint.json`` must match; ``--overwrite`` starts again); ``--resume`` without
``--config`` reads the run's own ``config.yaml``, so ``pstrack train --out RUN --resume`` is enough. Several GPUs:
``torchrun --nproc_per_node N -m pstrack.cli train ...``.
"""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

from pstrack.errors import PstrackError
from pstrack.folder_kind import writing_folder
from pstrack.runs import ARCHS
from pstrack.train import TrainConfig, ddp, load_train_config, train
from pstrack.commands import add_renamed

# flag destination -> TrainConfig field
_FLAGS = {"arch": "arch", "data": "data", "split": "split", "seqmap": "seqmap", "labels": "labels",
          "points": "points", "pseudo": "pseudo", "out": "out", "train_frames": "train_frames",
          "epochs": "epochs", "batch_size": "batch_size", "lr": "lr", "device": "device",
          "amp": "amp", "workers": "num_workers", "threads": "threads", "seed": "seed",
          "input_size": "input_size"}


def _input_size(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HxW, e.g. 288x384, got {text!r}") from None
    return h, w


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = TrainConfig()
    parser.add_argument("--arch", choices=ARCHS,
                        help="'dense': the point detector + BYTE (default); 'motip': Deformable DETR + "
                             "ID decoder trained on clips (model settings: MotipConfig); 'armot': "
                             "Deformable DETR + an autoregressive LM emitting ID tokens (ArmotConfig)")
    parser.add_argument("--data", help="dataset root, sequence folder or video (see find_sequences)")
    parser.add_argument("--split", help="split folder under the dataset root (e.g. train)")
    parser.add_argument("--seqmap", help="seqmap file (or name under ROOT/seqmaps/) of the sequences to use")
    parser.add_argument("--labels", choices=("points", "box"),
                        help="'points': point labels + pseudo boxes (default); 'box': gt boxes (baseline)")
    parser.add_argument("--points", help="points folder (<dir>/<seq>.txt), label mode 'points'")
    parser.add_argument("--pseudo", help="pseudo-box folder (<dir>/<seq>.txt), label mode 'points'")
    parser.add_argument("--out", required=True, help="run folder to write (or to resume)")
    parser.add_argument("--config", help="YAML file of TrainConfig keys (flags override it)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out from its checkpoint (rerunning the same "
                             "command does this by itself; without --config: the run's own config)")
    parser.add_argument("--overwrite", action="store_true",
                        help="delete the run in --out and train it again (a run made from other "
                             "settings or inputs is otherwise an error)")
    parser.add_argument("--epochs", type=int, help=f"epochs (default {d.epochs})")
    parser.add_argument("--batch-size", dest="batch_size", type=int,
                        help=f"images (clips for --arch motip) per step and process (default {d.batch_size})")
    parser.add_argument("--lr", type=float, help=f"base learning rate (default {d.lr:g}; backbone x {d.backbone_lr_mult:g})")
    parser.add_argument("--train-frames", dest="train_frames",
                        help="train on frames FIRST-LAST only (1-based, inclusive), e.g. 1-397")
    parser.add_argument("--input-size", dest="input_size", type=_input_size,
                        help="network input HxW in pixels, multiples of 32 (default %dx%d)" % d.input_size)
    parser.add_argument("--device", choices=("auto", "cpu", "cuda"), help="default auto")
    parser.add_argument("--amp", choices=("auto", "bf16", "fp16", "off"),
                        help="mixed precision (default auto: on a GPU bf16, or fp16 where it has no bf16; on a CPU bf16 only where it has bf16 units, else float32)")
    add_renamed(parser, "--loader-workers", "--workers", dest="workers", type=int,
                help="data-loader worker processes per training process (default 0)")
    parser.add_argument("--threads", type=int, help="torch CPU threads (default: torch's choice)")
    parser.add_argument("--seed", type=int, help=f"random seed (default {d.seed})")
    parser.add_argument("--no-cache-frames", dest="cache_frames", action="store_false", default=None,
                        help="read each training frame from disk when drawn instead of keeping all "
                             "resized frames in memory (large image-folder datasets)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars or epoch lines")
    g = parser.add_argument_group("model (DetectorConfig, or MotipConfig for --arch motip)")
    g.add_argument("--backbone", help="resnet18, resnet34, resnet50 or mobilenet_v2 (default: resnet18 dense, resnet50 motip)")
    g.add_argument("--pretrained", help="'imagenet' (mobilenet_v2: the weights pstrack[pretrained] installs), "
                                     "'torchvision' or a state-dict file for the backbone")
    adv = parser.add_argument_group("advanced", "ablation switches and tuning knobs; the defaults are the paper's and the benchmarks'")
    adv.add_argument("--box-loss", dest="box_loss", choices=("ugl", "ugl-laplace", "l1", "giou"),
                   help="default ugl (the paper's Gaussian NLL); ugl-laplace: the same weighting, Laplace likelihood")
    adv.add_argument("--no-pewa", dest="use_pewa", action="store_false", default=None,
                   help="train without PEWA")
    adv.add_argument("--no-augment", dest="augment", action="store_false", default=None,
                     help="train without augmentation")


def run(args: argparse.Namespace) -> int:
    overrides = {field: getattr(args, flag) for flag, field in _FLAGS.items()}
    overrides["augment"] = args.augment
    overrides["cache_frames"] = args.cache_frames
    if args.quiet:
        overrides["progress"] = False
    yaml_path = args.config
    saved = Path(args.out) / "config.yaml"
    if args.resume and yaml_path is None and saved.is_file():
        yaml_path = saved
    cfg = load_train_config(yaml_path, overrides, {"backbone": args.backbone, "pretrained": args.pretrained,
                                                   "box_loss": args.box_loss, "use_pewa": args.use_pewa})
    if cfg.data is None:
        raise PstrackError("no training data: pass --data ROOT")
    inputs = {"data": cfg.data, "points": cfg.points, "pseudo": cfg.pseudo}
    with (writing_folder(cfg.out, "run", lock=False, inputs=inputs, mark=False) if ddp.env_dist_info().is_main
          else contextlib.nullcontext()):
        run_dir = train(cfg, resume=args.resume, overwrite=args.overwrite)

    if ddp.env_dist_info().is_main:
        print(f"trained model: {run_dir / 'model.pt'} (config {run_dir / 'config.yaml'}, "
              f"losses {run_dir / 'losses.csv'})")
    return 0
