"""A few training steps on a toy R-CAUSTIC folder lower the loss and export a usable model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from caustic_ros.core.segmentation import OnnxSegmenter
from caustic_ros.datasets.rcaustic import find_samples, load_sample
from caustic_ros.errors import ConfigError
from caustic_ros.train.architectures import architecture_info
from caustic_ros.train.augment import AugmentConfig
from caustic_ros.train.data import split_samples
from caustic_ros.train.export import export_onnx
from caustic_ros.train.trainer import TrainConfig, train

TINY = dict(epochs=2, batch_size=8, samples_per_epoch=120, patch_size=64, validate_every=15,
            validation_patches=16, threads=1, seed=1)


def test_training_lowers_the_loss_and_exports_a_model_the_segmenter_runs(toy_dataset: Path, tmp_path: Path) -> None:
    split = split_samples(find_samples(toy_dataset), validation_fraction=0.2, seed=1)
    assert len(split.validation) == 1 and len(split.train) == 5
    train_images = [load_sample(s) for s in split.train]
    val_images = [load_sample(s) for s in split.validation]
    result = train(TrainConfig(**TINY), train_images, val_images, augment=AugmentConfig.none())
    losses = [entry.train_loss for entry in result.history]
    assert result.iterations == 30 and len(result.history) == 2
    assert losses[-1] < losses[0]
    assert result.history[-1].learning_rate == pytest.approx(0.001)
    path = export_onnx(result.model, tmp_path / "m.onnx", contract=architecture_info("causticnet").contract())
    probability = OnnxSegmenter(path, threads=1).probability(val_images[0].image)
    assert probability.shape == val_images[0].mask.shape


def test_the_same_seed_trains_the_same_weights(toy_dataset: Path) -> None:
    images = [load_sample(s) for s in find_samples(toy_dataset)]
    config = TrainConfig(**{**TINY, "epochs": 1, "samples_per_epoch": 24, "validate_every": 100})
    first = train(config, images[:4], images[4:])
    second = train(config, images[:4], images[4:])
    for a, b in zip(first.model.state_dict().values(), second.model.state_dict().values()):
        assert np.array_equal(a.numpy(), b.numpy())


def test_a_time_budget_stops_training_early(toy_dataset: Path) -> None:
    images = [load_sample(s) for s in find_samples(toy_dataset)]
    config = TrainConfig(**{**TINY, "epochs": 1000, "budget_minutes": 0.05})
    result = train(config, images[:4], images[4:])
    assert result.stopped_by_budget
    assert 0 < result.iterations < 1000 * config.iterations_per_epoch
    assert result.history[-1].learning_rate == pytest.approx(0.001)


def test_out_of_range_hyper_parameters_are_config_errors(toy_dataset: Path) -> None:
    images = [load_sample(s) for s in find_samples(toy_dataset)]
    with pytest.raises(ConfigError, match="batch size"):
        train(TrainConfig(batch_size=1), images, images)
    with pytest.raises(ConfigError, match="cuda|device"):
        train(TrainConfig(device="tpu"), images, images)


def test_bright_planes_follow_the_patch_geometry_and_weigh_the_loss(toy_dataset: Path) -> None:
    import dataclasses

    import torch

    from caustic_ros.train.data import random_batch
    from caustic_ros.train.trainer import segmentation_loss

    labelled = load_sample(find_samples(toy_dataset)[0])
    # A bright plane equal to the mask must come out of every flip, rotation and zoom equal to it.
    twin = dataclasses.replace(labelled, bright=labelled.mask.copy())
    batch = random_batch([twin], batch_size=6, patch_size=64, rng=np.random.default_rng(3), augment=AugmentConfig())
    assert batch.bright is not None and batch.bright.shape == batch.masks.shape
    assert torch.equal(batch.bright, batch.masks) and batch.masks.sum() > 0
    # Images without a bright plane get an all-zero one, so batches can mix both.
    plain = random_batch([labelled, twin], batch_size=8, patch_size=64, rng=np.random.default_rng(4),
                         augment=AugmentConfig.none())
    assert plain.bright is not None and plain.bright.shape == plain.masks.shape

    # A confident false positive costs more where the pixel is a bright object.
    logit = torch.full((1, 1, 4, 4), 3.0)
    target = torch.zeros_like(logit)
    bright = torch.zeros_like(logit)
    bright[..., :2, :] = 1.0
    plain_loss = segmentation_loss(logit, target, 0.0)
    weighted = segmentation_loss(logit, target, 0.0, 1.0 + 4.0 * bright)
    assert float(weighted) == pytest.approx(3.0 * float(plain_loss), rel=1e-5)
    with pytest.raises(ConfigError, match="bright weight"):
        TrainConfig(bright_weight=0.5).validate()


def test_validation_scores_bright_objects_where_the_images_know_them(toy_dataset: Path) -> None:
    import dataclasses
    import math

    import torch

    from caustic_ros.train.architectures import build_model, caustic_logit
    from caustic_ros.train.data import validation_batches
    from caustic_ros.train.trainer import evaluate

    labelled = load_sample(find_samples(toy_dataset)[0])
    # Every non-caustic pixel is a bright object: the flagged share is the false-positive rate.
    marked = dataclasses.replace(labelled, bright=~labelled.mask)
    torch.manual_seed(0)
    model = build_model("causticnet").eval()
    device = torch.device("cpu")
    plain = evaluate(model, validation_batches([labelled], patch_size=64, max_patches=8, batch_size=4, seed=0), device)
    batches = validation_batches([marked], patch_size=64, max_patches=8, batch_size=4, seed=0)
    scored = evaluate(model, batches, device)
    assert math.isnan(plain.bright_false_positive)
    flagged = negatives = 0
    with torch.no_grad():
        for batch in batches:
            predicted = caustic_logit(model(batch.images)) >= 0
            flagged += int((predicted & (batch.masks < 0.5)).sum())
            negatives += int((batch.masks < 0.5).sum())
    assert negatives > 0
    assert scored.bright_false_positive == pytest.approx(flagged / negatives)


def test_a_light_field_network_learns_the_gain_and_exports_it(tmp_path: Path) -> None:
    from caustic_ros.core.light_field import GAIN_THRESHOLD
    from caustic_ros.train.data import random_batch, render_synthetic_images

    images = render_synthetic_images(("sand_ripples",), 4, size=(96, 72), seed=3, light_field=True)
    assert all(image.gain is not None for image in images)
    # The label is physical: the mask is where the light reaches 1.3x the calm light.
    assert all(np.array_equal(image.mask, image.gain >= 1.0 + GAIN_THRESHOLD) for image in images)
    batch = random_batch(images, batch_size=4, patch_size=64, rng=np.random.default_rng(0), augment=AugmentConfig())
    assert batch.gain is not None and batch.gain.shape == (4, 1, 64, 64)
    # one geometric transform for image, mask and gain: the mask is still the thresholded gain
    assert bool(((batch.gain >= 1.0 + GAIN_THRESHOLD) == (batch.masks > 0.5)).float().mean() > 0.97)
    config = TrainConfig(**{**TINY, "architecture": "causticnet_gain"})
    result = train(config, images[:3], images[3:], augment=AugmentConfig.none())
    losses = [entry.train_loss for entry in result.history]
    assert losses[-1] < losses[0]
    path = export_onnx(result.model, tmp_path / "gain.onnx", contract=architecture_info("causticnet_gain").contract())
    segmenter = OnnxSegmenter(path, threads=1, inference_long_side=0)
    assert segmenter.predicts_gain and segmenter.contract.size_multiple == 8
    log_gain = segmenter.log_gain(images[3].image)
    assert log_gain.shape == images[3].mask.shape and np.isfinite(log_gain).all()
