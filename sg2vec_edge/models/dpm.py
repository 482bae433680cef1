"""DPM (Strickland et al. 2018): a ConvLSTM stack over a 5-frame grayscale window."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .config import DPM_FRAMES, DPM_HIDDEN, DPM_SIZE


class ConvLSTM(nn.Module):
    r"""One ConvLSTM layer run over a sequence, as the public DPM code's cell:

    the input is first mapped by a strided 1x1 convolution (C_in -> C_in), then
    ``[x_t', h_{t-1}]`` goes through a 5x5 convolution to the gates i, f, o
    (sigmoid) and g (tanh); ``c_t = f c_{t-1} + i g``, ``h_t = o tanh(c_t)``,
    starting from zeros.

    Shapes: [B, T, C_in, H, W] -> the whole hidden sequence [B, T, C_h, H/s, W/s].
    """

    def __init__(self, in_channels: int, hidden_channels: int = 8, kernel_size: int = 5, stride: int = 1):
        super().__init__()
        self.hidden_channels = hidden_channels
        self.conv_stride = nn.Conv2d(in_channels, in_channels, 1, stride=stride)
        self.conv = nn.Conv2d(in_channels + hidden_channels, 4 * hidden_channels, kernel_size, padding=kernel_size // 2)

    def _from_input(self, frame: Tensor) -> Tensor:
        """The gates' share of one step's input frame, bias included. The 5x5
        convolution over ``[x_t', h]`` is the sum of one over x_t' and one over h: no
        concatenation per step, and none over h at t = 0, where h is zero."""
        channels = self.conv_stride.in_channels
        return F.conv2d(
            self.conv_stride(frame), self.conv.weight[:, :channels], self.conv.bias, padding=self.conv.padding
        )

    def forward(self, x: Tensor) -> Tensor:
        state_weight = self.conv.weight[:, self.conv_stride.in_channels :]
        i, f, o, g = torch.split(self._from_input(x[:, 0]), self.hidden_channels, dim=1)
        c = torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        steps = [h]
        for t in range(1, x.size(1)):
            gates = self._from_input(x[:, t]) + F.conv2d(h, state_weight, padding=self.conv.padding)
            i, f, o, g = torch.split(gates, self.hidden_channels, dim=1)
            c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
            h = torch.sigmoid(o) * torch.tanh(c)
            steps.append(h)
        return torch.stack(steps, dim=1)


class DPM(nn.Module):
    r"""The DPM baseline as the sg2vec paper ran it.

    ConvLSTM(1 -> 8, stride 1); BatchNorm3d(5); ConvLSTM(8 -> 8, stride 2);
    BatchNorm3d(5); ConvLSTM(8 -> 8, stride 2); flatten all 5 steps (5*8*16*16 =
    10,240); Linear 64, ReLU; Linear 2; softmax. BatchNorm3d(5) sees [B, T, C, H, W],
    so it normalizes per time step, as the public code does.

    Input ``frames`` [B, 5, 1, 64, 64], raw 0-255 grayscale, oldest first (the
    public preprocessing does not normalize). Output ``probs`` [B, 2].
    """

    frames = DPM_FRAMES
    size = DPM_SIZE

    def __init__(self):
        super().__init__()
        self.convlstm1 = ConvLSTM(1, DPM_HIDDEN, 5, stride=1)
        self.bnorm3d_1 = nn.BatchNorm3d(self.frames)
        self.convlstm2 = ConvLSTM(DPM_HIDDEN, DPM_HIDDEN, 5, stride=2)
        self.bnorm3d_2 = nn.BatchNorm3d(self.frames)
        self.convlstm3 = ConvLSTM(DPM_HIDDEN, DPM_HIDDEN, 5, stride=2)
        self.linear1 = nn.Linear(self.frames * DPM_HIDDEN * (self.size // 4) ** 2, 64)
        self.linear2 = nn.Linear(64, 2)

    def first_layer(self, frames: Tensor) -> Tensor:
        """The first ConvLSTM's hidden sequence, normalized: [B, 5, 8, 64, 64]."""
        return self.bnorm3d_1(self.convlstm1(frames))

    def second_layer(self, frames: Tensor) -> Tensor:
        """The second ConvLSTM's hidden sequence, normalized: [B, 5, 8, 32, 32]."""
        return self.bnorm3d_2(self.convlstm2(self.first_layer(frames)))

    def features(self, frames: Tensor) -> Tensor:
        """The ConvLSTM stack's output, all 5 steps flattened: [B, 10,240]."""
        return torch.flatten(self.convlstm3(self.second_layer(frames)), 1)

    def scores(self, frames: Tensor) -> Tensor:
        """The pre-softmax class scores [B, 2]."""
        return self.linear2(torch.relu(self.linear1(self.features(frames))))

    def forward(self, frames: Tensor) -> Tensor:
        return torch.softmax(self.scores(frames), dim=-1)
