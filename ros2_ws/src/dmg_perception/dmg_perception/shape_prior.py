"""The shape prior: a class-conditioned denoising VAE on point clouds (PointNet encoder, PCN-style decoder).

Encoder: shared MLP on each point, max-pool, the global feature concatenated back to every point,
a second shared MLP, max-pool, then (with the class one-hot) mean and log-variance of z.
Decoder: from (z, class) a coarse cloud of `n_coarse` points by fully connected layers, then a
folding step that grows a small surface patch around every coarse point from 2-D patch
coordinates (u, v). The patch coordinates are continuous, so any number of fine points can be
decoded: training uses a few random (u, v) per coarse point, completion a dense grid.
Coordinates are metres outside; inside, the network works in decimetres so its values are O(1).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from dmg_perception.exceptions import UnknownClassError

UNIT = 10.0  # network units per metre


@dataclass
class PriorConfig:
    """Sizes of the shape prior network and the classes it knows."""

    classes: tuple[str, ...] = ("box", "can", "hammer", "spoon")
    dz: int = 32
    n_coarse: int = 256
    enc1: tuple[int, int] = (64, 128)
    enc2: tuple[int, int] = (256, 256)
    dec_hidden: tuple[int, int] = (256, 512)
    fold_hidden: int = 128
    patch: float = 0.05  # half side of the (u, v) patch, in network units


def split_linear(layer: nn.Linear, *parts: torch.Tensor) -> torch.Tensor:
    """layer(torch.cat(parts, -1)) with the parts broadcast against each other, without building the
    concatenation: each part times its own columns of the weight, the sums broadcast. A part shared
    by many rows (the global feature, the code) is multiplied once, not once per row."""
    out, start = layer.bias, 0
    for x in parts:
        out = out + x @ layer.weight[:, start : start + x.shape[-1]].T
        start += x.shape[-1]
    return out


def shared_mlp(sizes: list[int], last_relu: bool = True) -> nn.Sequential:
    """Per-point linear layers with ReLU between them."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or last_relu:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class PointNetEncoder(nn.Module):
    """PCN-style PointNet: points (B, N, 3) and class one-hot (B, C) to mean and log-variance of z."""

    def __init__(self, cfg: PriorConfig):
        super().__init__()
        self.mlp1 = shared_mlp([3, *cfg.enc1])
        self.mlp2 = shared_mlp([2 * cfg.enc1[-1], *cfg.enc2], last_relu=False)
        self.head = nn.Linear(cfg.enc2[-1] + len(cfg.classes), 2 * cfg.dz)

    def forward(self, P: torch.Tensor, onehot: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        f = self.mlp1(P)
        g = f.max(dim=1, keepdim=True).values
        # mlp2's first layer on [f, g] per point, with g's share (the same for every point) once
        h = self.mlp2[1:](split_linear(self.mlp2[0], f, g)).max(dim=1).values
        mu, logvar = self.head(torch.cat([h, onehot], dim=-1)).chunk(2, dim=-1)
        return mu, logvar.clamp(-12, 6)


class FoldingDecoder(nn.Module):
    """(z, class) to a coarse cloud (B, n_coarse, 3) and a fine cloud grown around its points."""

    def __init__(self, cfg: PriorConfig):
        super().__init__()
        self.cfg = cfg
        code = cfg.dz + len(cfg.classes)
        self.coarse = shared_mlp([code, *cfg.dec_hidden, 3 * cfg.n_coarse], last_relu=False)
        self.fold = shared_mlp([code + 3 + 2, cfg.fold_hidden, cfg.fold_hidden, 3], last_relu=False)

    def forward(
        self, z: torch.Tensor, onehot: torch.Tensor, uv: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """uv (K, 2) in [-1, 1]^2: K fine points per coarse point; returns (coarse, fine (B, n_coarse*K, 3))."""
        code = torch.cat([z, onehot], dim=-1)
        B, M, K = z.shape[0], self.cfg.n_coarse, uv.shape[0]
        coarse = self.coarse(code).view(B, M, 3)
        # the fold's first layer on [code, coarse point, uv] for every fine point, each share once
        h = split_linear(
            self.fold[0], code[:, None, None], coarse[:, :, None], (uv * self.cfg.patch)[None, None]
        )
        fine = coarse.unsqueeze(2) + self.fold[1:](h)
        return coarse, fine.reshape(B, M * K, 3)


class ShapePrior(nn.Module):
    """The VAE: enc(z | Pv, class), dec(z, class), and the isotropic Gaussian prior p(z) = N(0, I)."""

    def __init__(self, cfg: PriorConfig | None = None):
        super().__init__()
        self.cfg = cfg or PriorConfig()
        self.encoder = PointNetEncoder(self.cfg)
        self.decoder = FoldingDecoder(self.cfg)

    def onehot(self, object_class: str | list[str], batch: int = 1) -> torch.Tensor:
        """The class one-hot rows for a class name (repeated `batch` times) or a list of names."""
        names = [object_class] * batch if isinstance(object_class, str) else list(object_class)
        out = torch.zeros(len(names), len(self.cfg.classes))
        for i, name in enumerate(names):
            if name not in self.cfg.classes:
                raise UnknownClassError(
                    f"unknown object class {name!r}; the shape prior knows: {', '.join(self.cfg.classes)}"
                )
            out[i, self.cfg.classes.index(name)] = 1.0
        return out

    def encode(self, P: torch.Tensor, onehot: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log-variance of z for points P (B, N, 3) in metres."""
        return self.encoder(P * UNIT, onehot)

    def decode(
        self, z: torch.Tensor, onehot: torch.Tensor, uv: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Coarse and fine decoded clouds in metres."""
        coarse, fine = self.decoder(z, onehot, uv)
        return coarse / UNIT, fine / UNIT

    @staticmethod
    def neg_log_prior(z: torch.Tensor) -> torch.Tensor:
        """-log p(z) of the isotropic Gaussian prior, up to a constant: |z|^2 / 2."""
        return 0.5 * (z * z).sum(dim=-1)

    def save(self, path) -> None:
        """Weights (float16, to keep the file small) and the config."""
        state = {k: v.half() for k, v in self.state_dict().items()}
        torch.save({"config": asdict(self.cfg), "state": state}, path)

    @classmethod
    def load(cls, path) -> ShapePrior:
        """A model from a file written by save()."""
        data = torch.load(path, map_location="cpu", weights_only=True)
        cfg = PriorConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["config"].items()})
        model = cls(cfg)
        model.load_state_dict({k: v.float() for k, v in data["state"].items()})
        return model.eval()


def grid_uv(k: int) -> torch.Tensor:
    """A regular k x k grid of patch coordinates in [-1, 1]^2, as (k*k, 2)."""
    t = torch.linspace(-1, 1, k) if k > 1 else torch.zeros(1)
    u, v = torch.meshgrid(t, t, indexing="ij")
    return torch.stack([u.reshape(-1), v.reshape(-1)], dim=-1)
