"""The perception net's layout and its input/output conventions."""

from __future__ import annotations

import math

import torch

from frtools import constants as C
from frtools.models.perception import (
    PARAMETER_COUNT,
    PerceptionNet,
    count_parameters,
    log_depth,
    log_ranges,
    ranges_from_log,
)


def test_parameter_count_is_resnet18_with_one_channel_stem_and_two_heads() -> None:
    model = PerceptionNet()
    # torchvision's resnet18 has 11,689,512 with a 3-channel stem and a 1000-class head:
    # minus 2 * 64 * 7 * 7 stem weights and the 513,000 of the fc, plus 512->11 and 512->90.
    expected = 11_689_512 - 2 * 64 * 7 * 7 - 513_000 + (512 * 11 + 11) + (512 * 90 + 90)
    assert count_parameters(model) == expected == PARAMETER_COUNT == 11_222_053
    blocks = [len(stage) for stage in model.stages]
    assert blocks == [2, 2, 2, 2]
    assert [stage[0].conv1.out_channels for stage in model.stages] == [64, 128, 256, 512]
    assert model.stem[0].in_channels == 1


def test_forward_shapes_on_a_batch_of_metres() -> None:
    model = PerceptionNet().eval()
    with torch.no_grad():
        log11, log90 = model(torch.full((3, C.CAM_HEIGHT, C.CAM_WIDTH), 2.0))
    assert log11.shape == (3, C.J11)
    assert log90.shape == (3, C.J)


def test_no_return_reads_as_depth_max_and_depth_is_clipped() -> None:
    depth = torch.tensor([0.0, float("nan"), float("inf"), -1.0, 0.05, 1.0, 9.0])
    out = log_depth(depth)
    top, bottom = math.log2(C.DEPTH_MAX), math.log2(C.DEPTH_MIN)
    assert torch.allclose(out, torch.tensor([top, top, top, top, bottom, 0.0, top]))


def test_range_targets_and_outputs_convert_between_log2_and_metres() -> None:
    ranges = torch.tensor([0.0, 0.5, 2.0, 6.0, 7.5])
    assert torch.allclose(log_ranges(ranges), torch.log2(torch.tensor([0.05, 0.5, 2.0, 6.0, 6.0])))
    back = ranges_from_log(torch.tensor([-1.0, 1.0, 2.0, 3.0]))
    assert torch.allclose(back, torch.tensor([0.5, 2.0, 4.0, C.R_MAX]))
