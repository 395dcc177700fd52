"""The training loop of the paper's recipe (Sec. 4.1.1), with a wall-clock budget.

SGD, base learning rate 0.01, momentum 0.9, weight decay 5e-4, batch 60, 128 px
patches, 30 epochs of 10 000 patches, learning rate / 10 after epoch 20. With a
budget, progress is the larger of the iteration and the time fraction, so the
learning-rate drop happens at two thirds of whichever runs out first and training
stops when it does.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from caustic_ros.datasets.rcaustic import LabelledImage
from caustic_ros.errors import ConfigError
from caustic_ros.core.light_field import GAIN_RANGE
from caustic_ros.train.architectures import architecture_info, build_model, caustic_logit
from caustic_ros.train.augment import AugmentConfig
from caustic_ros.train.data import ImagePool, PatchBatch, random_batch, validation_batches


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters; the defaults are the paper's recipe.

    ``lr_drop_fraction`` is when the learning rate drops to a tenth, as a share of the
    training (the paper: after epoch 20 of 30); with a budget, a share of the budget.
    ``bright_weight`` multiplies the BCE on bright non-caustic object pixels, where the
    images know them (the synthetic world's white stones, shells and targets): a brightness
    cue alone flags them, and they are few, so without the weight the loss barely sees them.
    """

    architecture: str = "causticnet"
    epochs: int = 30
    learning_rate: float = 0.01
    momentum: float = 0.9
    weight_decay: float = 5e-4
    batch_size: int = 60
    lr_drop_fraction: float = 2.0 / 3.0
    patch_size: int = 128
    samples_per_epoch: int = 10_000
    budget_minutes: float | None = None
    dice_weight: float = 0.0
    bright_weight: float = 1.0
    validate_every: int = 100
    validation_patches: int = 600
    seed: int = 0
    threads: int = 0
    device: str = "cpu"

    def validate(self) -> None:
        """Raise :class:`ConfigError` on the first value out of range."""
        checks = [
            (self.epochs >= 1, f"epochs must be >= 1, got {self.epochs}"),
            (self.learning_rate > 0, f"learning rate must be > 0, got {self.learning_rate}"),
            (self.batch_size >= 2, f"batch size must be >= 2 (batch norm), got {self.batch_size}"),
            (self.patch_size >= 32, f"patch size must be >= 32, got {self.patch_size}"),
            (self.samples_per_epoch >= self.batch_size, "samples per epoch must be >= the batch size"),
            (self.budget_minutes is None or self.budget_minutes > 0, "budget minutes must be > 0"),
            (self.dice_weight >= 0, f"dice weight must be >= 0, got {self.dice_weight}"),
            (self.bright_weight >= 1, f"bright weight must be >= 1, got {self.bright_weight}"),
            (self.validate_every >= 1, "validate-every must be >= 1"),
            (self.threads >= 0, f"threads must be >= 0, got {self.threads}"),
            (0.0 < self.lr_drop_fraction <= 1.0, "the lr drop must come within training (fraction in (0, 1])"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ConfigError(msg)

    @property
    def iterations_per_epoch(self) -> int:
        return math.ceil(self.samples_per_epoch / self.batch_size)


@dataclasses.dataclass(frozen=True)
class ValidationMetrics:
    """Pixel metrics on the validation patches at probability 0.5 (paper Table 1).

    ``bright_false_positive`` is the share of bright non-caustic object pixels flagged as
    caustic (NaN when the validation images know no bright objects).
    """

    loss: float
    accuracy: float
    caustic_f1: float
    non_caustic_f1: float
    precision: float
    recall: float
    bright_false_positive: float = float("nan")


@dataclasses.dataclass(frozen=True)
class LogEntry:
    """One log line: mean training loss since the previous entry and validation metrics."""

    iteration: int
    epoch: float
    seconds: float
    learning_rate: float
    train_loss: float
    validation: ValidationMetrics


@dataclasses.dataclass(frozen=True)
class TrainResult:
    """The trained model (eval mode, on the CPU) and what happened."""

    model: torch.nn.Module
    history: tuple[LogEntry, ...]
    iterations: int
    epochs_completed: float
    seconds: float
    stopped_by_budget: bool

    @property
    def final(self) -> ValidationMetrics:
        return self.history[-1].validation


def _device(name: str) -> torch.device:
    if name == "cuda" and not torch.cuda.is_available():
        msg = "--device cuda asked for, but torch sees no CUDA device"
        raise ConfigError(msg)
    if name not in ("cpu", "cuda"):
        msg = f"device must be cpu or cuda, got {name!r}"
        raise ConfigError(msg)
    return torch.device(name)


def light_field_loss(output: torch.Tensor, target: torch.Tensor, gain: torch.Tensor | None, dice_weight: float,
                     pixel_weight: torch.Tensor | None = None, gain_weight: float = 1.0) -> torch.Tensor:
    """The loss of a light-field network (``(N, 1, H, W)`` log gain).

    The mask at the default threshold learns as a segmentation does (BCE plus Dice on the
    logit of :func:`caustic_logit`), so the decision boundary gets the same attention; the
    field itself adds a pixel-weighted L1 on the log gain where the images know it (NaN
    elsewhere, e.g. real photographs with masks only).
    """
    loss = segmentation_loss(output, target, dice_weight, pixel_weight, kind="log_gain")
    if gain is not None:
        known = torch.isfinite(gain)
        if bool(known.any()):
            low, high = GAIN_RANGE
            truth = torch.log(torch.where(known, gain, torch.ones_like(gain)).clamp(low, high))
            weight = known.float() if pixel_weight is None else known.float() * pixel_weight
            loss = loss + gain_weight * ((output - truth).abs() * weight).sum() / weight.sum().clamp_min(1.0)
    return loss


def segmentation_loss(output: torch.Tensor, target: torch.Tensor, dice_weight: float,
                      pixel_weight: torch.Tensor | None = None, *, kind: str = "probability") -> torch.Tensor:
    """BCE on the caustic logit (= 2-class cross-entropy) plus ``dice_weight`` x soft Dice loss.

    Args:
        output: ``(N, 1 or 2, H, W)`` network output.
        target: ``(N, 1, H, W)`` float 0/1.
        pixel_weight: optional ``(N, 1, H, W)`` BCE weight per pixel.
        kind: the architecture's contract output (``log_gain`` reads the output as a field).
    """
    logit = caustic_logit(output, kind)
    loss = F.binary_cross_entropy_with_logits(logit, target, weight=pixel_weight)
    if dice_weight > 0:
        probability = torch.sigmoid(logit)
        overlap = (probability * target).sum(dim=(1, 2, 3))
        total = probability.sum(dim=(1, 2, 3)) + target.sum(dim=(1, 2, 3))
        loss = loss + dice_weight * (1.0 - (2.0 * overlap + 1.0) / (total + 1.0)).mean()
    return loss


def evaluate(model: torch.nn.Module, batches: Sequence[PatchBatch], device: torch.device,
             dice_weight: float = 0.0, kind: str = "probability") -> ValidationMetrics:
    """Loss, accuracy and F1 of ``model`` on fixed batches (model left in eval mode); ``kind``
    is the architecture's contract output."""
    model.eval()
    tp = fp = fn = tn = 0
    bright_flagged = bright_total = 0
    loss_sum, count = 0.0, 0
    with torch.no_grad():
        for batch in batches:
            images, masks = batch.images.to(device), batch.masks.to(device)
            output = model(images)
            loss_sum += float(_loss(output, batch, masks, dice_weight, None, kind)) * len(images)
            count += len(images)
            predicted = caustic_logit(output, kind) >= 0
            truth = masks > 0.5
            tp += int((predicted & truth).sum())
            fp += int((predicted & ~truth).sum())
            fn += int((~predicted & truth).sum())
            tn += int((~predicted & ~truth).sum())
            if batch.bright is not None:
                objects = batch.bright.to(device) > 0.5
                bright_flagged += int((predicted & objects).sum())
                bright_total += int(objects.sum())
    precision = tp / max(tp + fp, 1)
    recall = tp / max(tp + fn, 1)
    return ValidationMetrics(
        loss=loss_sum / max(count, 1),
        accuracy=(tp + tn) / max(tp + tn + fp + fn, 1),
        caustic_f1=2 * tp / max(2 * tp + fp + fn, 1),
        non_caustic_f1=2 * tn / max(2 * tn + fn + fp, 1),
        precision=precision,
        recall=recall,
        bright_false_positive=bright_flagged / bright_total if bright_total else float("nan"),
    )


def _loss(output: torch.Tensor, batch: PatchBatch, masks: torch.Tensor, dice_weight: float,
          pixel_weight: torch.Tensor | None, kind: str) -> torch.Tensor:
    if kind == "log_gain":
        gain = None if batch.gain is None else batch.gain.to(output.device)
        return light_field_loss(output, masks, gain, dice_weight, pixel_weight)
    return segmentation_loss(output, masks, dice_weight, pixel_weight)


def train(config: TrainConfig, training: ImagePool | Sequence[LabelledImage],
          validation: Sequence[LabelledImage], *, augment: AugmentConfig = AugmentConfig(),
          log: Callable[[LogEntry], None] | None = None) -> TrainResult:
    """Train ``config.architecture`` from scratch on random augmented patches.

    Args:
        config: recipe and budget.
        training: the training images (a pool is refreshed every epoch).
        validation: held-out images; fixed patches of them are scored every
            ``config.validate_every`` iterations and at the end.
        augment: patch augmentation.
        log: called with each :class:`LogEntry`.

    Returns:
        The trained model on the CPU in eval mode, and the history.

    Raises:
        ConfigError: bad hyper-parameters or device.
        DatasetError: no validation images.
    """
    config.validate()
    device = _device(config.device)
    if config.threads:
        torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    rng = np.random.default_rng([config.seed, 0x7EA1])
    model = build_model(config.architecture).to(device)
    kind = architecture_info(config.architecture).output
    optimizer = torch.optim.SGD(model.parameters(), lr=config.learning_rate, momentum=config.momentum,
                                weight_decay=config.weight_decay)
    pool = training if isinstance(training, ImagePool) else None
    images = pool.images if pool else list(training)
    val_batches = validation_batches(validation, patch_size=config.patch_size,
                                     max_patches=config.validation_patches, batch_size=config.batch_size,
                                     seed=config.seed)
    if not val_batches:
        from caustic_ros.datasets.errors import DatasetError

        msg = "no validation patches"
        raise DatasetError(msg)
    per_epoch = config.iterations_per_epoch
    total_iterations = config.epochs * per_epoch
    drop_fraction = config.lr_drop_fraction
    budget_s = config.budget_minutes * 60.0 if config.budget_minutes else math.inf
    history: list[LogEntry] = []
    start = time.perf_counter()
    loss_sum, loss_count = 0.0, 0
    iteration = 0
    stopped_by_budget = False
    learning_rate = config.learning_rate
    while iteration < total_iterations:
        elapsed = time.perf_counter() - start
        progress = max(iteration / total_iterations, elapsed / budget_s)
        if progress >= 1.0:
            stopped_by_budget = True
            break
        learning_rate = config.learning_rate * (0.1 if progress >= drop_fraction else 1.0)
        for group in optimizer.param_groups:
            group["lr"] = learning_rate
        if pool and iteration and iteration % per_epoch == 0:
            pool.refresh()
            images = pool.images
        model.train()
        batch = random_batch(images, batch_size=config.batch_size, patch_size=config.patch_size, rng=rng,
                             augment=augment)
        output = model(batch.images.to(device))
        pixel_weight = None
        if config.bright_weight > 1 and batch.bright is not None:
            pixel_weight = (1.0 + (config.bright_weight - 1.0) * batch.bright).to(device)
        loss = _loss(output, batch, batch.masks.to(device), config.dice_weight, pixel_weight, kind)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        loss_sum += loss.item()
        loss_count += 1
        iteration += 1
        if iteration % config.validate_every == 0:
            history.append(_log_entry(model, val_batches, device, config, iteration, start, learning_rate,
                                      loss_sum / loss_count))
            loss_sum, loss_count = 0.0, 0
            if log:
                log(history[-1])
    if loss_count or not history:
        history.append(_log_entry(model, val_batches, device, config, iteration, start, learning_rate,
                                  loss_sum / max(loss_count, 1)))
        if log:
            log(history[-1])
    model = model.cpu().eval()
    return TrainResult(model=model, history=tuple(history), iterations=iteration,
                       epochs_completed=iteration / per_epoch, seconds=time.perf_counter() - start,
                       stopped_by_budget=stopped_by_budget)


def _log_entry(model: torch.nn.Module, batches: Sequence[PatchBatch], device: torch.device, config: TrainConfig,
               iteration: int, start: float, learning_rate: float, train_loss: float) -> LogEntry:
    metrics = evaluate(model, batches, device, config.dice_weight, architecture_info(config.architecture).output)
    return LogEntry(iteration=iteration, epoch=iteration / config.iterations_per_epoch,
                    seconds=time.perf_counter() - start, learning_rate=learning_rate, train_loss=train_loss,
                    validation=metrics)
