"""The losses on cases small enough to compute by hand."""

import math

import pytest
import torch

from vlc_trainer.losses import contrastive_loss, failure_rise, ranking_loss, vlc_loss


def test_contrastive_by_hand():
    # 2 captions, 2 matched successes, 1 failure column; scale 1.
    final = torch.tensor([[2.0, 0.0, 1.0], [0.0, 3.0, 3.0]])
    loss, v2t = contrastive_loss(final, 1.0)
    t2v = (-math.log(math.e**2 / (math.e**2 + 1 + math.e)) - math.log(math.e**3 / (1 + 2 * math.e**3))) / 2
    v2t_hand = (-math.log(math.e**2 / (math.e**2 + 1)) - math.log(math.e**3 / (1 + math.e**3))) / 2
    assert v2t.item() == pytest.approx(v2t_hand, rel=1e-6)
    assert loss.item() == pytest.approx((t2v + v2t_hand) / 2, rel=1e-6)


def test_failures_are_negatives_only():
    final = torch.tensor([[2.0, 0.0], [0.0, 2.0]])
    with_failure = torch.cat([final, torch.tensor([[5.0], [5.0]])], dim=1)
    # A failure scored high under a caption raises caption->video loss ...
    assert contrastive_loss(with_failure, 1.0)[0] > contrastive_loss(final, 1.0)[0]
    # ... but never the video->caption term: a failure has no caption to pick.
    assert contrastive_loss(with_failure, 1.0)[1] == contrastive_loss(final, 1.0)[1]


def test_scale_sharpens():
    final = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    assert contrastive_loss(final, 10.0)[0] < contrastive_loss(final, 1.0)[0]


def test_ranking_by_hand():
    rising = torch.tensor([[0.0, 1.0, 2.0, 3.0]])
    falling = torch.tensor([[3.0, 1.0, 2.0, 0.0]])  # drops of 2 and 2, one rise
    assert ranking_loss(rising).item() == 0.0
    assert ranking_loss(falling).item() == pytest.approx((2 + 0 + 2) / 3)


def test_a_decreasing_success_is_penalised_and_a_failure_never_enters_ranking():
    T = 4
    up = torch.arange(T, dtype=torch.float32)
    scores = torch.zeros(2, 3, T)  # 2 captions x (2 successes + 1 failure) x T
    scores[0, 0], scores[1, 1] = up, up  # matched successes rise
    base = vlc_loss(scores, 1.0, alpha=33.0)
    assert base["ranking"].item() == 0.0

    failing_down = scores.clone()
    failing_down[:, 2] = up.flip(0)  # a failure whose score falls over time
    assert vlc_loss(failing_down, 1.0)["ranking"].item() == 0.0

    success_down = scores.clone()
    success_down[1, 1] = up.flip(0)  # one matched success falls by 1 per step
    out = vlc_loss(success_down, 1.0, alpha=33.0)
    assert out["ranking"].item() == pytest.approx(3 / 6)  # 3 drops over 2 x 3 pairs
    assert out["loss"].item() == pytest.approx(out["contrastive"].item() + 33.0 * 0.5, rel=1e-6)


def test_gradients_flow_through_both_terms():
    scores = torch.randn(3, 5, 6, requires_grad=True)
    vlc_loss(scores, torch.tensor(2.0)).get("loss").backward()
    assert scores.grad is not None and scores.grad[:, :, :-1].abs().sum() > 0  # ranking reaches early steps


def test_failure_rise_by_hand_is_measured_and_not_trained_on():
    failures = torch.tensor([[[0.0, 1.0, 1.0, 3.0]], [[2.0, 1.0, 0.0, 0.0]]])  # (C=2, F=1, T=4)
    assert failure_rise(failures).item() == pytest.approx((1 + 0 + 2 + 0 + 0 + 0) / 6)
    pair = torch.zeros(2, 3, 4, requires_grad=True)  # 2 captions, 2 successes, 1 failure
    with torch.no_grad():
        pair[:, 2] = failures[:, 0]
    paper = vlc_loss(pair, 1.0)
    assert paper["failure_rise"].item() == pytest.approx(0.5)
    assert paper["loss"].item() == pytest.approx((paper["contrastive"] + 33 * paper["ranking"]).item())
    assert not paper["failure_rise"].requires_grad  # a diagnostic: no gradient
    assert failure_rise(torch.zeros(2, 0, 4)).item() == 0.0  # a batch without failures
