"""ResNet backbones (torchvision's) that return the four stage outputs C2..C5, and the loading
of pretrained weights: torchvision's ImageNet weights or a state dict saved on disk.

Levels are named like torchvision's stages: ``layer1`` (C2, stride 4), ``layer2`` (C3, stride
8), ``layer3`` (C4, stride 16), ``layer4`` (C5, stride 32). The module's parameter names are
torchvision's ResNet names without ``fc`` (``conv1.weight``, ``layer1.0.bn1.weight`` ...), so
a torchvision ResNet state dict loads as it is.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import torch
import torchvision
from torch import nn
from torchvision.ops import FrozenBatchNorm2d

from pstrack.errors import PstrackError

LEVELS = ("layer1", "layer2", "layer3", "layer4")
STRIDES = {"layer1": 4, "layer2": 8, "layer3": 16, "layer4": 32}
# name -> (torchvision builder, weights enum name, channels of layer1..layer4)
ARCHS = {
    "resnet18": ("resnet18", "ResNet18_Weights", (64, 128, 256, 512)),
    "resnet34": ("resnet34", "ResNet34_Weights", (64, 128, 256, 512)),
    "resnet50": ("resnet50", "ResNet50_Weights", (256, 512, 1024, 2048)),
}


class ResNetBackbone(nn.Module):
    """torchvision ResNet without its classifier; ``forward`` returns C2..C5.

    Args:
        name: ``'resnet18'``, ``'resnet34'`` or ``'resnet50'``.
        frozen_bn: use :class:`torchvision.ops.FrozenBatchNorm2d` (fixed statistics and
            affine, the usual choice with pretrained weights and small batches) instead of
            trainable ``BatchNorm2d``.
    """

    def __init__(self, name: str = "resnet18", frozen_bn: bool = False):
        super().__init__()
        if name not in ARCHS:
            raise PstrackError(f"unknown backbone {name!r} (known: {', '.join(ARCHS)})")
        builder, _, chans = ARCHS[name]
        norm = FrozenBatchNorm2d if frozen_bn else nn.BatchNorm2d
        net = getattr(torchvision.models, builder)(weights=None, norm_layer=norm)
        self.name = name
        self.conv1, self.bn1, self.relu, self.maxpool = net.conv1, net.bn1, net.relu, net.maxpool
        self.layer1, self.layer2, self.layer3, self.layer4 = (
            net.layer1, net.layer2, net.layer3, net.layer4)
        self.channels = dict(zip(LEVELS, chans))

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """``x``: ``(B, 3, H, W)`` normalised image -> ``{'layer1': (B, C2, H/4, W/4), ...,
        'layer4': (B, C5, H/32, W/32)}``."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        out = {}
        for name in LEVELS:
            x = getattr(self, name)(x)
            out[name] = x
        return out


def _torchvision_state_dict(name: str) -> dict[str, torch.Tensor]:
    """ImageNet weights of ``name`` through torchvision's weights API (downloads into the
    torch hub cache if they are not there yet)."""
    weights = getattr(torchvision.models, ARCHS[name][1]).DEFAULT
    try:
        return weights.get_state_dict(progress=False, check_hash=True)
    except Exception as exc:  # no network, bad cache file ...
        cache = Path(torch.hub.get_dir()) / "checkpoints"
        raise PstrackError(
            f"cannot load torchvision's ImageNet weights {weights} from {weights.url} "
            f"({type(exc).__name__}: {exc}); without network access, put the file in {cache} "
            "or pass a saved state dict as `pretrained`", cache) from None


def read_state_dict(path: Path) -> dict[str, torch.Tensor]:
    """Tensors of a saved state dict: a plain ``{name: tensor}`` or a checkpoint holding one
    under ``'model'`` / ``'state_dict'``."""
    if not path.is_file():
        raise PstrackError("pretrained weights file not found", path)
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise PstrackError(f"cannot read a state dict ({type(exc).__name__}: {exc})",
                           path) from None
    for key in ("model", "state_dict"):
        if isinstance(obj, Mapping) and isinstance(obj.get(key), Mapping):
            obj = obj[key]
    if not isinstance(obj, Mapping) or not all(torch.is_tensor(v) for v in obj.values()):
        raise PstrackError("file does not hold a state dict of tensors", path)
    return dict(obj)


def backbone_weights(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The backbone part of a state dict: a full :class:`PointDetector` one (keys
    ``backbone.*``) or a backbone / torchvision ResNet one (classifier ``fc.*`` dropped)."""
    if any(k.startswith("backbone.") for k in state):
        return {k[len("backbone."):]: v for k, v in state.items() if k.startswith("backbone.")}
    return {k: v for k, v in state.items() if not k.startswith("fc.")}


def load_pretrained(backbone: ResNetBackbone, pretrained: str | Path) -> None:
    """Initialise ``backbone`` from ``'torchvision'`` (ImageNet weights) or a file path
    (backbone, torchvision ResNet or full-detector state dict). Raises :class:`PstrackError`
    naming the file when it is missing, unreadable, or its tensors do not fit."""
    if str(pretrained) == "torchvision":
        source, state = None, _torchvision_state_dict(backbone.name)
    else:
        source = Path(pretrained)
        state = read_state_dict(source)
    state = backbone_weights(state)
    own = backbone.state_dict()
    missing = [k for k in own if k not in state and not k.endswith("num_batches_tracked")]
    if len(missing) == len([k for k in own if not k.endswith("num_batches_tracked")]):
        raise PstrackError(f"no {backbone.name} backbone weights found (keys look like "
                           f"{sorted(state)[:3]})", source)
    if missing:
        raise PstrackError(f"{len(missing)} {backbone.name} backbone tensors missing, "
                           f"e.g. {missing[:3]}", source)
    extra = [k for k in state if k not in own and not k.endswith("num_batches_tracked")]
    if extra:
        raise PstrackError(f"{len(extra)} tensors a {backbone.name} backbone does not have, "
                           f"e.g. {extra[:3]} (another architecture?)", source)
    bad = [k for k in own if k in state and tuple(state[k].shape) != tuple(own[k].shape)]
    if bad:
        raise PstrackError(f"tensor shapes do not fit a {backbone.name} backbone, e.g. {bad[0]}: "
                           f"{tuple(state[bad[0]].shape)} vs {tuple(own[bad[0]].shape)}", source)
    backbone.load_state_dict({k: v for k, v in state.items() if k in own}, strict=False)


def load_model_weights(model: nn.Module, path: str | Path, what: str) -> nn.Module:
    """Load a full-model state dict (plain, or a checkpoint with it under ``'model'``) into
    ``model``; PEWA tensors (training-only) may be present or absent. Any other mismatch
    raises :class:`PstrackError` naming the file and ``what`` the model is."""
    path = Path(path)
    state = read_state_dict(path)
    try:
        result = model.load_state_dict(state, strict=False)
    except RuntimeError as exc:
        raise PstrackError(f"state dict does not fit the {what} config: {exc}", path) from None
    missing = [k for k in result.missing_keys if not k.startswith("pewa.")]
    unexpected = [k for k in result.unexpected_keys if not k.startswith("pewa.")]
    if missing or unexpected:
        raise PstrackError(f"state dict does not fit the {what} config (missing "
                           f"{missing[:3]}, unexpected {unexpected[:3]})", path)
    return model


def build_backbone(name: str, pretrained: str | Path | None, frozen_bn: bool | None) -> ResNetBackbone:
    """A :class:`ResNetBackbone`, its weights loaded from ``pretrained`` (``'torchvision'`` or
    a file) when given; batch-norm frozen when ``frozen_bn`` says so (``None``: frozen
    exactly when pretrained weights are loaded)."""
    frozen = pretrained is not None if frozen_bn is None else frozen_bn
    backbone = ResNetBackbone(name, frozen_bn=frozen)
    if pretrained is not None:
        load_pretrained(backbone, pretrained)
    return backbone
