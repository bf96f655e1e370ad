"""Frame encoders for the pixel baselines: a trunk plus a linear head to the embedding.

- ``resnet18``: ResNet-18 (He et al. 2016), written here with torchvision's exact
  parameter names and shapes (``conv1``, ``bn1``, ``layer1`` .. ``layer4`` of
  BasicBlocks with ``downsample.0/.1``), so a torchvision ImageNet weights file loads
  into it (:func:`load_torchvision_weights`); XIRL's ``resnet18_linear`` replaces the
  classifier ``fc`` by the linear head. Random initialisation unless weights are given.
- ``small_cnn``: four stride-2 3x3 convolutions (16, 32, 32, 64 channels, batch norm,
  ReLU) and global average pooling, about 8 M multiply-adds at 112 px: sized for
  training and stepping on a CPU.

Input: float images ``(B, 3, H, W)`` in [0, 1]; the encoder subtracts ImageNet's mean
and divides by its standard deviation itself (what torchvision's weights expect).
Embeddings are not normalised (XIRL's setting).
"""

from __future__ import annotations

import os

import torch
from torch import nn

ENCODERS = ("small_cnn", "resnet18")
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
SMALL_CNN_CHANNELS = (16, 32, 32, 64)


class BasicBlock(nn.Module):
    """torchvision's ResNet BasicBlock (two 3x3 convolutions and a shortcut)."""

    def __init__(self, in_channels: int, channels: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, channels, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(channels)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(channels, channels, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(channels)
        self.downsample = None
        if stride != 1 or in_channels != channels:
            self.downsample = nn.Sequential(nn.Conv2d(in_channels, channels, 1, stride, bias=False),
                                            nn.BatchNorm2d(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        shortcut = x if self.downsample is None else self.downsample(x)
        return self.relu(out + shortcut)


class ResNet18Trunk(nn.Module):
    """ResNet-18 up to its global average pool: 512 features. Names as torchvision's."""

    features = 512

    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        widths = (64, 128, 256, 512)
        previous = 64
        for index, width in enumerate(widths, start=1):
            stride = 1 if index == 1 else 2
            setattr(self, f"layer{index}", nn.Sequential(BasicBlock(previous, width, stride), BasicBlock(width, width)))
            previous = width
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        # torchvision's initialisation: He-normal convolutions, unit batch-norm scales.
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(module, nn.BatchNorm2d):
                nn.init.ones_(module.weight)
                nn.init.zeros_(module.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return torch.flatten(self.avgpool(x), 1)


class SmallCNNTrunk(nn.Module):
    """Four stride-2 convolutions with batch norm and ReLU, then a global average pool."""

    features = SMALL_CNN_CHANNELS[-1]

    def __init__(self):
        super().__init__()
        layers: list[nn.Module] = []
        previous = 3
        for width in SMALL_CNN_CHANNELS:
            layers += [nn.Conv2d(previous, width, 3, 2, 1, bias=False), nn.BatchNorm2d(width), nn.ReLU(inplace=True)]
            previous = width
        self.convs = nn.Sequential(*layers)
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.convs(x).mean(dim=(2, 3))


TRUNKS = {"small_cnn": SmallCNNTrunk, "resnet18": ResNet18Trunk}


class ImageEncoder(nn.Module):
    """``trunk`` then ``head`` (linear): images ``(B, 3, H, W)`` in [0, 1] -> ``(B, E)``."""

    def __init__(self, name: str = "small_cnn", embedding_size: int = 32, image_size: int = 112):
        super().__init__()
        if name not in TRUNKS:
            raise ValueError(f"unknown image encoder {name!r}; choose one of {ENCODERS}")
        if type(embedding_size) is not int or embedding_size < 1:
            raise ValueError(f"embedding_size must be a positive integer, got {embedding_size!r}")
        if type(image_size) is not int or not 32 <= image_size <= 512:
            raise ValueError(f"image_size must be an integer from 32 to 512, got {image_size!r}")
        self.name, self.embedding_size, self.image_size = name, embedding_size, image_size
        self.trunk = TRUNKS[name]()
        self.head = nn.Linear(self.trunk.features, embedding_size)
        # Constants, not buffers: not part of the state dict a checkpoint stores.
        self._mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
        self._std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)

    def config(self) -> dict:
        return {"name": self.name, "embedding_size": self.embedding_size, "image_size": self.image_size}

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must have shape (B, 3, H, W), got {tuple(images.shape)}")
        mean, std = self._mean.to(images.device, images.dtype), self._std.to(images.device, images.dtype)
        return self.head(self.trunk((images - mean) / std))

    def _apply(self, fn, *args, **kwargs):  # .to(device) moves the constants too
        result = super()._apply(fn, *args, **kwargs)
        self._mean, self._std = fn(self._mean), fn(self._std)
        return result


def saved_state(encoder: ImageEncoder) -> dict[str, torch.Tensor]:
    """The state dict a checkpoint holds: every float tensor (batch norm's
    ``num_batches_tracked`` counters, integers used only without a momentum, left out)."""
    return {k: v for k, v in encoder.state_dict().items() if not k.endswith("num_batches_tracked")}


def load_torchvision_weights(encoder: ImageEncoder, path: str | os.PathLike) -> None:
    """Load a torchvision ResNet-18 weights file (``resnet18-f37072fd.pth``, ImageNet)
    into ``encoder``'s trunk; its classifier ``fc`` is dropped, the head stays as it is.
    Read with ``torch.load(weights_only=True)``: tensors only, nothing unpickled."""
    if encoder.name != "resnet18":
        raise ValueError(f"pretrained weights are for the resnet18 encoder, not {encoder.name!r}")
    where = str(path)
    if not os.path.isfile(where):
        raise FileNotFoundError(f"pretrained weights file {where} does not exist")
    try:
        state = torch.load(where, map_location="cpu", weights_only=True)
    except Exception as exc:  # pickle errors, zip errors, unsafe globals
        raise ValueError(f"{where}: not a torch weights file that loads with weights_only=True ({exc})") from exc
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"{where}: expected a state dict of tensors (torchvision's resnet18 weights)")
    trunk_state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    expected = encoder.trunk.state_dict()
    missing = sorted(set(expected) - set(trunk_state))
    unexpected = sorted(set(trunk_state) - set(expected))
    wrong = [f"{k}: file {tuple(trunk_state[k].shape)} vs resnet18 {tuple(expected[k].shape)}"
             for k in sorted(set(expected) & set(trunk_state)) if trunk_state[k].shape != expected[k].shape]
    if missing or unexpected or wrong:
        parts = [f"missing {missing[:5]}" if missing else "", f"unexpected {unexpected[:5]}" if unexpected else "",
                 f"wrong shapes {wrong[:5]}" if wrong else ""]
        raise ValueError(f"{where}: not torchvision ResNet-18 weights: " + "; ".join(p for p in parts if p))
    encoder.trunk.load_state_dict({k: v.to(expected[k].dtype) for k, v in trunk_state.items()})
