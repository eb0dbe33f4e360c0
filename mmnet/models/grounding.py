"""One-stage visual grounding of a referring expression (audio-visual robotic sorting, Sec. 5.1, after the
one-stage grounding of its reference [32], Yang et al., ICCV 2019).

- Text: word embeddings, a Bi-GRU, and word attention with a learned context vector (the word level of the
  hierarchical attention of the paper's reference [33]) pooling the GRU states into ``f_t``.
- Vision: a Darknet-style backbone trained from scratch (3x3 convolutions with batch norm and Leaky ReLU,
  a stride-2 convolution into each stage, residual blocks of a 1x1 then a 3x3 convolution), far smaller
  than Darknet-53 (widths 16-256 instead of 32-1024, 7 residual blocks instead of 23: about 1.2 M
  parameters instead of 40 M, so that it trains from scratch in minutes on two CPU cores). Three feature
  levels: ``f_v1`` at stride 16 (with the stride-32 stage's context merged in), ``f_v2`` at 8, ``f_v3`` at
  4; each with the 8 coordinate channels of [32] (cell edges and centre in [-1, 1], and the cell size).
- Fusion, the paper's equations: ``f_m1 = σ(f_t W_t) ⊙ σ(f_v1 W_v1)``; for ``i = 2, 3``, ``f_mi =
  [σ(Up(f_m(i-1)) W_m(i-1)), σ(f_vi W_vi)]`` (2x nearest upsampling; the 1x1 projection is applied before
  the upsampling, which gives the same result for nearest upsampling at a quarter of the cost), σ the
  Leaky ReLU; a bottom-up path of 2x downsampling (3x3 stride-2 convolution) and concatenation with the
  level's ``f_m``, twice, to ``f'_m1``.
- Head, YOLO-style on ``f'_m1``: three dilated 3x3 convolutions (receptive field over the whole image, so
  that "on the left of the orange" can be read) and per cell and anchor a score and a box ``(tx, ty, tw,
  th)``: centre ``(cell + sigmoid(t)) * stride``, size ``anchor * exp(t)``. One box per expression: the
  highest score over all cells and anchors (a softmax over them, as in [32]).

Boxes are ``[x1, y1, x2, y2]`` in pixels of the model's input image; box operations are torchvision's.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.ops import box_convert, box_iou, nms

STRIDE = 16
"""Input pixels per cell of ``f'_m1``, where the head predicts."""
COORDINATES = 8


def conv_bn(cin: int, cout: int, kernel: int = 3, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    """Darknet's unit: convolution (no bias), batch norm, Leaky ReLU (slope 0.1)."""
    padding = dilation * (kernel // 2)
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride, padding, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.LeakyReLU(0.1),
    )


class Residual(nn.Module):
    """Darknet's residual block: ``x + conv3x3(conv1x1(x))`` with half the channels in between."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.body = nn.Sequential(conv_bn(channels, channels // 2, 1), conv_bn(channels // 2, channels, 3))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


class DarknetBackbone(nn.Module):
    """A stride-2 stem and four stages (strides 4, 8, 16, 32), each a stride-2 convolution and residual
    blocks; returns three levels.

    Args:
        widths: channels of the stem and of the four stages.
        blocks: residual blocks of the four stages.
    """

    def __init__(self, widths: Sequence[int] = (16, 32, 64, 128, 256), blocks: Sequence[int] = (1, 2, 2, 2)):
        super().__init__()
        if len(widths) != 5 or len(blocks) != 4:
            raise ValueError(f"widths needs 5 entries and blocks 4, got {list(widths)} and {list(blocks)}")
        self.stem = conv_bn(3, widths[0], 3, 2)
        self.stages = nn.ModuleList(
            nn.Sequential(
                conv_bn(widths[i], widths[i + 1], 3, 2), *[Residual(widths[i + 1]) for _ in range(blocks[i])]
            )
            for i in range(4)
        )
        self.context = conv_bn(widths[3] + widths[4], widths[3], 1)
        self.channels = (widths[3], widths[2], widths[1])
        """Channels of ``f_v1``, ``f_v2``, ``f_v3``."""

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``[S, 3, H, W]`` float images (H, W multiples of 32) -> ``f_v1 [S, C1, H/16, W/16]``,
        ``f_v2 [S, C2, H/8, W/8]``, ``f_v3 [S, C3, H/4, W/4]``."""
        x = self.stem(images)
        v3 = self.stages[0](x)
        v2 = self.stages[1](v3)
        v1 = self.stages[2](v2)
        deepest = self.stages[3](v1)
        v1 = self.context(torch.cat([v1, F.interpolate(deepest, size=v1.shape[-2:], mode="nearest")], 1))
        return v1, v2, v3


def coordinate_channels(height: int, width: int, device=None) -> torch.Tensor:
    """[32]'s ``[8, height, width]`` coordinate map: each cell's left, top, right, bottom edge and centre
    x, y in [-1, 1], and 1/width, 1/height."""
    xs = torch.arange(width, device=device, dtype=torch.float32)
    ys = torch.arange(height, device=device, dtype=torch.float32)
    x0, x1, xc = xs / width * 2 - 1, (xs + 1) / width * 2 - 1, (xs + 0.5) / width * 2 - 1
    y0, y1, yc = ys / height * 2 - 1, (ys + 1) / height * 2 - 1, (ys + 0.5) / height * 2 - 1
    planes = [
        x0[None].expand(height, width),
        y0[:, None].expand(height, width),
        x1[None].expand(height, width),
        y1[:, None].expand(height, width),
        xc[None].expand(height, width),
        yc[:, None].expand(height, width),
        torch.full((height, width), 1.0 / width, device=device),
        torch.full((height, width), 1.0 / height, device=device),
    ]
    return torch.stack(planes)


class TextEncoder(nn.Module):
    """Token ids -> embeddings -> Bi-GRU -> word attention (a learned context vector scores each word's
    ``tanh`` projection; softmax over the valid words) -> ``f_t [E, 2 * hidden]``."""

    def __init__(self, vocab_size: int, embedding: int = 64, hidden: int = 128, attention: int = 128) -> None:
        super().__init__()
        self.embedding = nn.Embedding(vocab_size, embedding, padding_idx=0)
        self.gru = nn.GRU(embedding, hidden, batch_first=True, bidirectional=True)
        self.project = nn.Linear(2 * hidden, attention)
        self.context = nn.Parameter(torch.randn(attention) * 0.1)
        self.out_features = 2 * hidden

    def forward(self, tokens: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """``tokens`` long ``[E, L]`` (0 pads) and ``lengths`` ``[E]`` -> ``[E, out_features]``."""
        packed = nn.utils.rnn.pack_padded_sequence(
            self.embedding(tokens), lengths.cpu(), batch_first=True, enforce_sorted=False
        )
        states, _ = self.gru(packed)
        states, _ = nn.utils.rnn.pad_packed_sequence(states, batch_first=True, total_length=tokens.shape[1])
        scores = torch.tanh(self.project(states)) @ self.context
        valid = torch.arange(tokens.shape[1], device=tokens.device)[None] < lengths.to(tokens.device)[:, None]
        weights = scores.masked_fill(~valid, float("-inf")).softmax(-1)
        return (weights[..., None] * states).sum(1)


class GroundingModel(nn.Module):
    """The one-stage grounding network.

    Args:
        vocab_size: token ids in ``[0, vocab_size)`` (0 pads).
        anchors: ``[A, 2]`` anchor widths and heights in input pixels.
        widths: the backbone's channels (stem and four stages).
        blocks: the backbone's residual blocks per stage.
        text_hidden: GRU units per direction.
        fusion: channels of ``f_m1``, ``f_m2``, ``f_m3`` (the last two even: half from each input).
        head: channels of the head's convolutions.
    """

    def __init__(
        self,
        vocab_size: int,
        anchors: Sequence[Sequence[float]],
        widths: Sequence[int] = (16, 32, 64, 128, 256),
        blocks: Sequence[int] = (1, 2, 2, 2),
        text_hidden: int = 128,
        fusion: Sequence[int] = (128, 128, 64),
        head: int = 128,
    ) -> None:
        super().__init__()
        d1, d2, d3 = fusion
        if d2 % 2 or d3 % 2:
            raise ValueError(f"fusion channels of levels 2 and 3 must be even, got {list(fusion)}")
        self.backbone = DarknetBackbone(widths, blocks)
        c1, c2, c3 = self.backbone.channels
        self.text = TextEncoder(vocab_size, hidden=text_hidden)
        self.w_t = nn.Linear(self.text.out_features, d1)
        self.w_v1 = nn.Conv2d(c1 + COORDINATES, d1, 1)
        self.w_m1 = nn.Conv2d(d1, d2 // 2, 1)
        self.w_v2 = nn.Conv2d(c2 + COORDINATES, d2 // 2, 1)
        self.w_m2 = nn.Conv2d(d2, d3 // 2, 1)
        self.w_v3 = nn.Conv2d(c3 + COORDINATES, d3 // 2, 1)
        self.down3 = conv_bn(d3, d2, 3, 2)
        self.merge2 = conv_bn(2 * d2, d2, 1)
        self.down2 = conv_bn(d2, d1, 3, 2)
        self.merge1 = conv_bn(2 * d1, d1, 1)
        self.register_buffer("anchors", torch.as_tensor(anchors, dtype=torch.float32).reshape(-1, 2))
        n_anchors = len(self.anchors)
        self.head = nn.Sequential(
            conv_bn(d1, head, 3),
            conv_bn(head, head, 3, dilation=2),
            conv_bn(head, head, 3, dilation=4),
            nn.Conv2d(head, n_anchors * 5, 1),
        )

    def visual(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """uint8 ``[S, 3, H, W]`` -> ``σ(f_vi W_vi)`` for the three levels (per scene, before any text)."""
        levels = self.backbone(images.float() / 255.0 - 0.5)
        out = []
        for v, w in zip(levels, (self.w_v1, self.w_v2, self.w_v3), strict=True):
            coords = coordinate_channels(*v.shape[-2:], device=v.device).expand(len(v), -1, -1, -1)
            out.append(F.leaky_relu(w(torch.cat([v, coords], 1)), 0.1))
        return out[0], out[1], out[2]

    def forward(
        self, images: torch.Tensor, tokens: torch.Tensor, lengths: torch.Tensor, scene: torch.Tensor
    ) -> torch.Tensor:
        """Raw head outputs of ``E`` expressions on ``S`` images.

        Args:
            images: uint8 ``[S, 3, H, W]`` (H, W multiples of 32).
            tokens, lengths: the expressions' token ids ``[E, L]`` and lengths ``[E]``.
            scene: long ``[E]``, the image of each expression.

        Returns:
            ``[E, A, H/16, W/16, 5]``: score logit, tx, ty, tw, th per anchor and cell.
        """
        v1, v2, v3 = self.visual(images)
        t = F.leaky_relu(self.w_t(self.text(tokens, lengths)), 0.1)
        m1 = t[:, :, None, None] * v1[scene]
        m2 = torch.cat([_up(F.leaky_relu(self.w_m1(m1), 0.1)), v2[scene]], 1)
        m3 = torch.cat([_up(F.leaky_relu(self.w_m2(m2), 0.1)), v3[scene]], 1)
        p2 = self.merge2(torch.cat([self.down3(m3), m2], 1))
        p1 = self.merge1(torch.cat([self.down2(p2), m1], 1))
        out = self.head(p1)
        e, _, h, w = out.shape
        return out.view(e, len(self.anchors), 5, h, w).permute(0, 1, 3, 4, 2)


def _up(x: torch.Tensor) -> torch.Tensor:
    return F.interpolate(x, scale_factor=2, mode="nearest")


def decode(
    raw: torch.Tensor, anchors: torch.Tensor, stride: int = STRIDE
) -> tuple[torch.Tensor, torch.Tensor]:
    """``raw [E, A, h, w, 5]`` -> score logits ``[E, A*h*w]`` and boxes ``[E, A*h*w, 4]`` (xyxy, input px)."""
    e, a, h, w, _ = raw.shape
    ys, xs = torch.meshgrid(
        torch.arange(h, device=raw.device), torch.arange(w, device=raw.device), indexing="ij"
    )
    cx = (xs + raw[..., 1].sigmoid()) * stride
    cy = (ys + raw[..., 2].sigmoid()) * stride
    bw = anchors[:, 0, None, None] * raw[..., 3].clamp(max=6).exp()
    bh = anchors[:, 1, None, None] * raw[..., 4].clamp(max=6).exp()
    boxes = box_convert(torch.stack([cx, cy, bw, bh], -1), "cxcywh", "xyxy")
    return raw[..., 0].reshape(e, -1), boxes.reshape(e, -1, 4)


def assign(
    targets: Sequence[torch.Tensor], anchors: torch.Tensor, grid: tuple[int, int], stride: int = STRIDE
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The positive (anchor, cell) of each target box: the cell holding its centre and the anchor whose
    shape fits it best (IoU of boxes centred together).

    Args:
        targets: per expression, ``[n_i, 4]`` boxes (xyxy, input px), ``n_i >= 1``.
        anchors: ``[A, 2]``.
        grid: ``(h, w)`` cells.

    Returns:
        ``expression [P]``, flat position ``[P]`` into ``A*h*w``, and the regression targets ``[P, 4]``:
        the centre's offset in its cell (in [0, 1)) and ``log(size / anchor)``.
    """
    h, w = grid
    rows, positions, regression = [], [], []
    centred = torch.cat([-anchors / 2, anchors / 2], 1)
    for e, boxes in enumerate(targets):
        cxcywh = box_convert(boxes, "xyxy", "cxcywh")
        shapes = torch.cat([-cxcywh[:, 2:] / 2, cxcywh[:, 2:] / 2], 1)
        best = box_iou(shapes, centred).argmax(1)
        gx = (cxcywh[:, 0] / stride).clamp(0, w - 1e-4)
        gy = (cxcywh[:, 1] / stride).clamp(0, h - 1e-4)
        i, j = gy.long(), gx.long()
        rows.append(torch.full((len(boxes),), e, dtype=torch.long))
        positions.append((best * h + i) * w + j)
        regression.append(
            torch.stack(
                [
                    gx - j,
                    gy - i,
                    torch.log(cxcywh[:, 2] / anchors[best, 0]),
                    torch.log(cxcywh[:, 3] / anchors[best, 1]),
                ],
                1,
            )
        )
    return torch.cat(rows), torch.cat(positions), torch.cat(regression)


def grounding_loss(
    raw: torch.Tensor, targets: Sequence[torch.Tensor], anchors: torch.Tensor, box_weight: float = 1.0
) -> torch.Tensor:
    """[32]'s loss: cross-entropy of the softmax over every (anchor, cell) against the positives (uniform
    over them where an expression has several, as "the bottle with capsule" has every bottle for the eyes),
    plus ``box_weight`` times the squared error of the positives' ``(sigmoid(tx), sigmoid(ty), tw, th)``."""
    e, a, h, w, _ = raw.shape
    rows, positions, regression = assign([t.to(raw.device) for t in targets], anchors, (h, w))
    rows, positions, regression = rows.to(raw.device), positions.to(raw.device), regression.to(raw.device)
    scores = raw[..., 0].reshape(e, -1)
    wanted = torch.zeros_like(scores)
    wanted.index_put_((rows, positions), torch.ones_like(positions, dtype=scores.dtype), accumulate=True)
    wanted = wanted / wanted.sum(1, keepdim=True)
    confidence = F.cross_entropy(scores, wanted)
    predicted = raw[..., 1:].reshape(e, -1, 4)[rows, positions]
    predicted = torch.cat([predicted[:, :2].sigmoid(), predicted[:, 2:]], 1)
    return confidence + box_weight * F.mse_loss(predicted, regression, reduction="sum") / max(len(rows), 1)


def top_boxes(raw: torch.Tensor, anchors: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Each expression's one box: the highest-scoring ``[E, 4]`` and its softmax probability ``[E]``."""
    scores, boxes = decode(raw, anchors)
    probs = scores.softmax(-1)
    best = probs.argmax(-1)
    index = torch.arange(len(best), device=best.device)
    return boxes[index, best], probs[index, best]


def candidate_boxes(
    raw: torch.Tensor, anchors: torch.Tensor, ratio: float = 0.1, iou: float = 0.3, limit: int = 8
) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Every object an expression may mean: per expression, the boxes whose probability is at least
    ``ratio`` times the best one's, after non-maximum suppression at ``iou`` (torchvision's ``nms``),
    best first, at most ``limit``: ``[(boxes [k, 4], probabilities [k])]``."""
    scores, boxes = decode(raw, anchors)
    probs = scores.softmax(-1)
    out = []
    for p, b in zip(probs, boxes, strict=True):
        order = p.argsort(descending=True)[: 20 * limit]
        p, b = p[order], b[order]
        keep = p >= ratio * p[0]
        p, b = p[keep], b[keep]
        kept = nms(b, p, iou)[:limit]
        out.append((b[kept], p[kept]))
    return out
