"""A CLIP tower end to end on the tiny real dataset: vlc-features caches it, vlc-train trains on
the cache, and the checkpoint serves over the bus the scores it gives in process."""

import pathlib

import numpy as np
import pytest
import torch

from vlc_service import checkpoint
from vlc_service.model import ModelConfig
from vlc_service.model.critic import window
from vlc_service.streaming import LoadedModel
from vlc_trainer import features_cli
from vlc_trainer.data import Dataset
from vlc_trainer.train import Args, main

TASKS = "reach-v3,drawer-open-v3"


@pytest.mark.slow
@pytest.mark.parametrize("library", ["open_clip", "transformers"])
def test_cached_trained_and_served_over_the_bus(library, clip_dirs, dataset_copy, tmp_path, sessions, serve, kit):
    path = str(clip_dirs[library])
    summary = features_cli.main(features_cli.Args(data=(dataset_copy,), image_encoder="clip", clip_path=path,
                                                  tower_tune_blocks=1, progress=False))  # fmt: skip
    built = summary[str(dataset_copy)]
    assert built["computed"] == built["episodes"] == len(Dataset(dataset_copy))
    assert pathlib.Path(built["cache"]).name.startswith("clip-32px-cut1-v1-")

    model = ModelConfig(image_encoder="clip", text_encoder="clip", clip_path=path, tower_tune_blocks=1, width=32,
                        heads=2)  # fmt: skip
    main(Args(data=(dataset_copy,), out=tmp_path / "run", tasks=TASKS, steps=4, captions_per_batch=2,
              failures_per_batch=2, eval_every=2, val_fraction=0.3, model=model, progress=False, seed=0))  # fmt: skip
    config = checkpoint.read_config(tmp_path / "run" / "best")
    assert config.tower["name"] == "clip" and config.tower["library"] == library
    critic, config = checkpoint.load(tmp_path / "run" / "best")
    loaded = LoadedModel(critic, config.version, config)

    serve(loaded)
    actor = kit.Actor(sessions[1])
    video = Dataset(dataset_copy).load(next(iter(Dataset(dataset_copy)))).frames[:9]  # (9, 32, 32, 3) as rendered
    caption = "open the drawer"
    for t, frame in enumerate(video):
        actor.send("ep-0", t, frame, caption, last=t == len(video) - 1)
    answers = actor.answers(len(video))
    with torch.no_grad():
        clips = torch.from_numpy(np.stack([video[window(t, 12)] for t in range(len(video))]))  # (T, 12, 32, 32, 3)
        expected = critic(clips, [caption] * len(video))[:, -1].numpy()  # (T,): every window through the whole model
    np.testing.assert_allclose([a.score for a in answers], expected, atol=1e-5)
    assert {a.model_version for a in answers} == {config.version}


def test_vlc_features_refuses_a_clip_tower_without_its_directory():
    with pytest.raises(ValueError, match="need --model.clip-path"):
        features_cli.Args(data=(), image_encoder="clip")
