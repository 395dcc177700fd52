"""Every architecture builds, runs any size it declares, and returns logits the loss reads."""

from __future__ import annotations

import pytest
import torch

from caustic_ros.errors import ConfigError
from caustic_ros.train.architectures import (
    ARCHITECTURES,
    DEFAULT_ARCHITECTURE,
    architecture_info,
    build_model,
    caustic_logit,
)
from caustic_ros.train.flops import torch_flops

RESNET_BASED = tuple(name for name in ARCHITECTURES if "resnet" in name)
LIGHT = tuple(name for name in ARCHITECTURES if name not in RESNET_BASED)


def _forward(name: str, height: int, width: int) -> torch.Tensor:
    torch.manual_seed(0)
    model = build_model(name).eval()
    channels = 4 if architecture_info(name).reference else 3
    with torch.no_grad():
        return model(torch.rand(1, channels, height, width))


@pytest.mark.parametrize("name", LIGHT)
def test_light_architectures_return_one_logit_per_pixel(name: str) -> None:
    output = _forward(name, 64, 64)
    assert output.shape == (1, 1, 64, 64)
    assert torch.isfinite(output).all()
    assert architecture_info(name).output == ("log_gain" if name.startswith("causticnet_gain") else "probability")


def test_a_light_field_network_reads_its_log_gain_as_the_mask_logit_at_the_threshold() -> None:
    import math

    log_gain = torch.tensor([[[[math.log(1.3), math.log(2.0), 0.0]]]])
    logit = caustic_logit(log_gain, "log_gain")
    assert abs(float(logit[0, 0, 0, 0])) < 1e-5
    assert float(logit[0, 0, 0, 1]) > 0 > float(logit[0, 0, 0, 2])
    assert architecture_info("causticnet_gain").size_multiple == 8


def test_the_full_resolution_head_starts_as_the_plain_network_and_stays_real_time() -> None:
    torch.manual_seed(0)
    model = build_model("causticnet_gain_fullres").eval()
    image = torch.rand(1, 3, 48, 64)
    with torch.no_grad():
        with_head = model(image)
        head, model.full_resolution_head = model.full_resolution_head, None
        without_head = model(image)
    assert torch.equal(with_head, without_head)
    # Once trained, the head changes the field at full resolution.
    torch.nn.init.normal_(head[-1].weight)
    model.full_resolution_head = head
    with torch.no_grad():
        assert not torch.allclose(model(image), without_head)
    assert architecture_info("causticnet_gain_fullres").size_multiple == 8
    plain = torch_flops(build_model("causticnet_gain"), 480, 640).flops
    assert plain < torch_flops(model, 480, 640).flops < 1.5 * plain


@pytest.mark.slow
@pytest.mark.parametrize("name", RESNET_BASED)
def test_torchvision_architectures_return_two_class_logits(name: str) -> None:
    output = _forward(name, 64, 64)
    assert output.shape == (1, 2, 64, 64)
    assert caustic_logit(output).shape == (1, 1, 64, 64)
    assert architecture_info(name).output == "logits2"


def test_causticnet_is_the_default_and_takes_sizes_of_no_particular_multiple() -> None:
    assert DEFAULT_ARCHITECTURE == "causticnet"
    assert architecture_info("causticnet").size_multiple == 1
    assert _forward("causticnet", 37, 53).shape == (1, 1, 37, 53)


def test_causticnet_stays_within_its_real_time_flop_budget() -> None:
    # 640x480 must run in about 20 ms on two cores: well under a GFLOP.
    flops = torch_flops(build_model("causticnet"), 480, 640)
    assert 0.2e9 < flops.flops < 0.6e9


def test_the_video_network_takes_the_reference_as_a_fourth_channel_at_about_the_same_cost() -> None:
    assert architecture_info("causticnet_video").reference
    assert not architecture_info("causticnet").reference
    single = torch_flops(build_model("causticnet"), 480, 640).flops
    video = torch_flops(build_model("causticnet_video"), 480, 640, channels=4).flops
    assert single < video < 1.1 * single


def test_caustic_logit_of_two_classes_is_their_difference() -> None:
    logits = torch.tensor([[[[1.0]], [[3.5]]]])
    assert caustic_logit(logits).item() == pytest.approx(2.5)


def test_unknown_architectures_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="causticnet"):
        build_model("resnet9000")
