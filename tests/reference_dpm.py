"""The public DPM code's structure (AICPS/sg-collision-prediction DPM/), transcribed
for tests: Camera -> three ConvLSTMs with a cell_list, zero state from init_hidden,
BatchNorm3d over the time axis, with its camera list made a ModuleList (the fix for
its untrained-stack bug), so its state_dict carries ``camera_models.0.*`` keys."""

from __future__ import annotations

import torch
from torch import nn


class ConvLSTMCell(nn.Module):
    def __init__(self, input_dim, hidden_dim, stride):
        super().__init__()
        self.hidden_dim = hidden_dim
        self.conv = nn.Conv2d(input_dim + hidden_dim, 4 * hidden_dim, (5, 5), padding=(2, 2), bias=True)
        self.conv_stride = nn.Conv2d(input_dim, input_dim, (1, 1), stride=stride, bias=True)

    def forward(self, x, state):
        h, c = state
        combined = self.conv(torch.cat([self.conv_stride(x), h], dim=1))
        cc_i, cc_f, cc_o, cc_g = torch.split(combined, self.hidden_dim, dim=1)
        c = torch.sigmoid(cc_f) * c + torch.sigmoid(cc_i) * torch.tanh(cc_g)
        return torch.sigmoid(cc_o) * torch.tanh(c), c


class ConvLSTM(nn.Module):
    def __init__(self, input_dim, hidden_dim, stride=(1, 1)):
        super().__init__()
        self.stride = stride
        self.cell_list = nn.ModuleList([ConvLSTMCell(input_dim, hidden_dim, stride)])

    def forward(self, x):
        b, t, _, height, width = x.size()
        h = torch.zeros(b, 8, height // self.stride[0], width // self.stride[1])
        c = torch.zeros_like(h)
        out = []
        for step in range(t):
            h, c = self.cell_list[0](x[:, step], [h, c])
            out.append(h)
        return torch.stack(out, dim=1)


class Camera(nn.Module):
    def __init__(self):
        super().__init__()
        self.bnorm3d_1 = nn.BatchNorm3d(5)
        self.bnorm3d_2 = nn.BatchNorm3d(5)
        self.convlstm1 = ConvLSTM(1, 8)
        self.convlstm2 = ConvLSTM(8, 8, (2, 2))
        self.convlstm3 = ConvLSTM(8, 8, (2, 2))

    def forward(self, x):
        x = self.convlstm3(self.bnorm3d_2(self.convlstm2(self.bnorm3d_1(self.convlstm1(x)))))
        return x.flatten(1)


class PublicDPM(nn.Module):
    def __init__(self):
        super().__init__()
        self.camera_models = nn.ModuleList([Camera()])
        self.linear1 = nn.Linear(10240, 64)
        self.linear2 = nn.Linear(64, 2)

    def forward(self, x):
        features = self.camera_models[0](x)
        return torch.softmax(self.linear2(torch.relu(self.linear1(features))), dim=-1)
