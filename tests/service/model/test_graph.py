"""The tower as a graph for serving: the same features and scores as the eager modules, batch size free."""

import numpy as np
import pytest
import torch

from vlc_client.render_spec import RenderSpec
from vlc_service.checkpoint_files import CheckpointConfig
from vlc_service.model import Critic, ModelConfig
from vlc_service.model.graph import PaddedBatches, tower_graph
from vlc_service.settings import Inference
from vlc_service.streaming import LoadedModel, StepInput, StreamingScorer

TOWER = ModelConfig(image_encoder="efficientnet-lite0", text_encoder="hashed", text_dim=16, width=32,
                    heads=2)  # fmt: skip
CONFIG = CheckpointConfig(model=TOWER, render=RenderSpec(width=32, height=32))


def critic(seed=0, **changes) -> Critic:
    torch.manual_seed(seed)
    return Critic(ModelConfig(**{**TOWER.to_dict(), **changes})).eval()


def frames(n, seed=0, size=32) -> torch.Tensor:
    return torch.from_numpy(np.random.default_rng(seed).integers(0, 256, (n, size, size, 3), dtype=np.uint8))


@pytest.mark.parametrize("changes", [{}, {"tower_tune_blocks": 2}])
def test_a_traced_tower_gives_the_eager_features_at_any_batch_size(changes):
    model = critic(**changes)
    traced = tower_graph(model, "trace", 32)
    for n in (1, 3, 7):
        x = frames(n, seed=n)
        with torch.inference_mode():
            assert torch.allclose(traced(x), model.encode_frozen(x), atol=1e-5), (changes, n)


def test_graphs_are_made_once_per_tower_and_reused_by_the_next_checkpoint():
    first, second = critic(seed=0), critic(seed=1)  # two checkpoints, one frozen tower
    assert tower_graph(first, "trace", 32) is tower_graph(second, "trace", 32)
    assert tower_graph(critic(tower_tune_blocks=1), "trace", 32) is not tower_graph(first, "trace", 32)


def test_eager_and_critics_without_a_pretrained_tower_get_no_graph():
    assert tower_graph(critic(), "eager", 32) is None
    assert tower_graph(Critic(ModelConfig.tiny()), "trace", 32) is None  # the CNN is trained: nothing frozen
    with pytest.raises(ValueError, match="unknown graph mode 'jit'"):
        tower_graph(critic(), "jit", 32)


def test_padded_batches_run_powers_of_two_and_return_the_real_rows():
    sizes = []

    def doubled(x: torch.Tensor) -> torch.Tensor:
        sizes.append(len(x))
        return x.float() * 2

    padded = PaddedBatches(doubled)
    for n in (1, 2, 3, 5, 8, 9):
        x = frames(n, seed=n)
        out = padded(x)
        assert out.shape == (n, 32, 32, 3) and torch.equal(out, x.float() * 2)
    assert sizes == [1, 2, 4, 8, 8, 16]


def stream(model: LoadedModel, video: np.ndarray, episode: str) -> list[float]:
    scorer = StreamingScorer(model)
    return [scorer.process([StepInput("a", episode, t, "open the drawer", f)])[0].score for t, f in enumerate(video)]


def test_a_server_model_on_the_traced_tower_streams_the_eager_scores():
    model, video = critic(), frames(15, seed=3).numpy()
    eager = LoadedModel(model, "v", CONFIG)
    traced = LoadedModel(model, "v", CONFIG, inference=Inference(graph="trace"))
    traced.warm_up()
    np.testing.assert_allclose(stream(traced, video, "e"), stream(eager, video, "e"), atol=1e-5)
    np.testing.assert_allclose(traced.score_video(video, "open the drawer"), eager.score_video(video, "open the drawer"),
                               atol=1e-5)  # fmt: skip


def test_bf16_autocast_scores_stay_near_float32():
    model, video = critic(), frames(6, seed=4).numpy()
    exact = LoadedModel(model, "v", CONFIG).score_video(video, "open the drawer")
    rounded = LoadedModel(model, "v", CONFIG, inference=Inference(graph="eager", bf16=True)).score_video(
        video, "open the drawer"
    )
    assert np.abs(rounded - exact).max() < 0.05 * max(1.0, np.abs(exact).max())
    assert not np.array_equal(rounded, exact)  # autocast did run


def test_compile_is_refused_on_a_cpu_with_the_reason_and_the_alternative():
    with pytest.raises(ValueError, match="--graph compile is for CUDA, not cpu.*use --graph trace"):
        LoadedModel(critic(), "v", CONFIG, inference=Inference(graph="compile"))
