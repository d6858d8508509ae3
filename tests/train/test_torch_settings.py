"""``train.sb3.train.distribution_validation``: torch distribution checks, switched, restored."""

from __future__ import annotations

import pytest
import torch
from torch.distributions import Distribution, Normal

from train.sb3.train import distribution_validation


def test_distribution_validation_switches_and_restores():
    before = Distribution._validate_args
    bad_scale = torch.tensor([-1.0])
    with distribution_validation(False):
        Normal(torch.zeros(1), bad_scale)  # unchecked: no error
        with distribution_validation(True):
            with pytest.raises(ValueError, match="scale"):
                Normal(torch.zeros(1), bad_scale)
        assert Distribution._validate_args is False
    assert Distribution._validate_args is before


def test_distribution_validation_restores_after_an_error():
    before = Distribution._validate_args
    with pytest.raises(RuntimeError, match="boom"):
        with distribution_validation(not before):
            raise RuntimeError("boom")
    assert Distribution._validate_args is before
