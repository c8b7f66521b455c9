"""End-to-end: every policy type trained by `lerobot-train` (offline, CPU, a few steps) on tiny datasets.

All runs go through lerobot-train's entry point in one subprocess (see `lerobot_train_many`) so that the
lerobot import is paid once; the missing-column check runs the `lerobot-train` executable itself.
"""

import json

import numpy as np
import pytest
import torch
from _policy_utils import (
    lerobot_many,
    lerobot_train,
    make_tiny_demos,
    pretrained_dir,
    train_args,
    trained_params,
    write_dataset,
)
from lerobot.utils.constants import OBS_STATE

pytestmark = pytest.mark.slow

TYPES = ["pacer", "pacer_bc", "pacer_wbc", "pacer_bcrnn", "pacer_ileed"]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """Datasets, then all lerobot-train runs (in order: later runs start from earlier checkpoints)."""
    work = tmp_path_factory.mktemp("policy_train")
    demos = make_tiny_demos()
    n, bad = len(demos.state), demos.corrupted[:, None]
    zero = np.where(demos.corrupted, 0.0, 1.0)
    roots = {
        # weight 0 on the corrupted frames, clean target there
        "curated": write_dataset(work / "curated", demos, weight=zero),
        # same, but absurd targets on the weight-0 frames: must not matter
        "zero_garbage": write_dataset(
            work / "zero_garbage", demos, weight=zero, target=demos.clean_action + 50 * bad
        ),
        # the absurd targets with weight 1: must matter
        "one_garbage": write_dataset(
            work / "one_garbage", demos, weight=np.ones(n), target=demos.clean_action + 50 * bad
        ),
        # unit weights, raw targets: pacer must train exactly like BC
        "unit": write_dataset(work / "unit", demos, weight=np.ones(n), target=demos.action),
        "raw": write_dataset(work / "raw", demos, curated=False),
    }
    # the real pipeline: pacer-curate's own curation of the raw dataset (issue 3's CLI function)
    try:
        from pacer_curate import curate_dataset

        curate_dataset(roots["raw"], work / "pacer_curate_out")
        roots["pacer_curate_out"], curate_error = work / "pacer_curate_out", ""
    except Exception as exc:  # reported by the test that needs it, not by every test of the module
        curate_error = f"{type(exc).__name__}: {exc}"
    out = {}

    def run(name: str, root: str, *args: str, steps: int = 3) -> list[str]:
        out[name] = work / "out" / name
        return ["lerobot-train", *train_args(roots[root], out[name], *args, steps=steps)]

    runs = {t: run(t, "curated", f"--policy.type={t}") for t in TYPES if t != "pacer_ileed"}
    runs["pacer_ileed"] = run(
        "pacer_ileed", "curated", "--policy.type=pacer_ileed", "--policy.warmup_steps=1"
    )
    runs["zero_garbage"] = run("zero_garbage", "zero_garbage", "--policy.type=pacer")
    runs["one_garbage"] = run("one_garbage", "one_garbage", "--policy.type=pacer")
    runs["unit"] = run("unit", "unit", "--policy.type=pacer")
    runs["sample_weighting"] = run(
        "sample_weighting", "curated", "--policy.type=pacer", "--sample_weighting.type=uniform"
    )
    runs["finetune"] = run("finetune", "curated", f"--policy.path={pretrained_dir(out['pacer'])}")
    runs["finetune_ileed"] = run(
        "finetune_ileed", "curated", f"--policy.path={pretrained_dir(out['pacer_ileed'])}"
    )
    runs["finetune_raw"] = run("finetune_raw", "raw", f"--policy.path={pretrained_dir(out['pacer'])}")
    if not curate_error:
        runs["on_pacer_curate_out"] = run("on_pacer_curate_out", "pacer_curate_out", "--policy.type=pacer")
    runs["resume"] = [
        "lerobot-train",
        "--resume=true",
        f"--config_path={pretrained_dir(out['pacer']) / 'train_config.json'}",
        "--steps=5",
        "--save_freq=5",
    ]
    for policy_type in ["pacer", "pacer_bcrnn"]:  # closed-loop rollouts in the Franka wiping env plugin
        out[f"eval_{policy_type}"] = work / "out" / f"eval_{policy_type}"
        runs[f"eval_{policy_type}"] = [
            "lerobot-eval",
            f"--policy.path={pretrained_dir(out[policy_type], '000003')}",
            "--policy.device=cpu",
            "--env.type=pacer_wipe",
            "--env.episode_length=15",
            "--eval.n_episodes=2",
            "--eval.batch_size=2",
            "--eval.use_async_envs=false",
            f"--output_dir={out[f'eval_{policy_type}']}",
        ]
    results = dict(zip(runs, lerobot_many(list(runs.values()), work), strict=True))
    return {"roots": roots, "out": out, "results": results, "curate_error": curate_error}


def _ok(work, name: str) -> None:
    result = work["results"][name]
    assert result["ok"], f"lerobot-train run '{name}' failed: {result['error']}"


@pytest.mark.parametrize("policy_type", TYPES)
def test_lerobot_train_writes_a_checkpoint_that_loads_for_evaluation(work, policy_type):
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()  # what lerobot-eval does: discovers lerobot_policy_pacer
    _ok(work, policy_type)
    path = pretrained_dir(work["out"][policy_type], "000003")
    policy = get_policy_class(policy_type).from_pretrained(path)
    assert policy.config.type == policy_type
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(path))
    policy.reset()
    obs = {OBS_STATE: torch.tensor([1.0, 0.0])}
    action = post(policy.select_action(pre(obs)))
    assert action.shape == (1, 2) and torch.isfinite(action).all()
    chunk = policy.predict_action_chunk(pre(obs))
    assert chunk.shape == (1, 1, 2)
    saved = trained_params(work["out"][policy_type], "000003")
    loaded = policy.state_dict()
    for key, value in saved.items():
        torch.testing.assert_close(loaded[key].cpu(), value)


def test_pacer_trains_on_the_output_of_pacer_curate(work):
    assert not work["curate_error"], f"pacer-curate failed on the tiny dataset: {work['curate_error']}"
    _ok(work, "on_pacer_curate_out")
    assert (pretrained_dir(work["out"]["on_pacer_curate_out"]) / "model.safetensors").is_file()


@pytest.mark.parametrize("policy_type", ["pacer", "pacer_bcrnn"])
def test_lerobot_eval_rolls_out_a_trained_checkpoint(work, policy_type):
    _ok(work, f"eval_{policy_type}")
    info = json.loads((work["out"][f"eval_{policy_type}"] / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2


def test_zero_weight_frames_have_no_influence_on_lerobot_train(work):
    _ok(work, "pacer")
    _ok(work, "zero_garbage")
    _ok(work, "one_garbage")
    reference = trained_params(work["out"]["pacer"], "000003")  # "last" moves on with the resume run
    zero = trained_params(work["out"]["zero_garbage"])
    one = trained_params(work["out"]["one_garbage"])
    for key in reference:
        torch.testing.assert_close(zero[key], reference[key], rtol=0, atol=0)
    assert any(not torch.allclose(one[key], reference[key]) for key in reference)


def test_pacer_with_unit_weights_and_raw_targets_trains_exactly_like_bc(work):
    _ok(work, "unit")
    _ok(work, "pacer_bc")  # same observations and actions as the unit dataset
    pacer, bc = trained_params(work["out"]["unit"]), trained_params(work["out"]["pacer_bc"])
    assert pacer.keys() == bc.keys()
    for key in pacer:
        torch.testing.assert_close(pacer[key], bc[key], rtol=1e-6, atol=1e-7)


def test_lerobot_sample_weighting_uses_the_per_sample_losses(work):
    # --sample_weighting calls forward(reduction="none") and averages with its own weights (uniform here)
    _ok(work, "sample_weighting")
    weighted = trained_params(work["out"]["sample_weighting"])
    reference = trained_params(work["out"]["pacer"], "000003")
    for key in reference:
        torch.testing.assert_close(weighted[key], reference[key], rtol=1e-4, atol=1e-6)


def test_policy_path_fine_tunes_with_the_curated_weights(work):
    for name, source in [("finetune", "pacer"), ("finetune_ileed", "pacer_ileed")]:
        _ok(work, name)
        before, after = trained_params(work["out"][source], "000003"), trained_params(work["out"][name])
        assert any(not torch.allclose(before[k], after[k]) for k in before if k != "train_step")
    assert int(trained_params(work["out"]["finetune_ileed"])["train_step"]) == 6


def test_policy_path_fine_tuning_on_an_uncurated_dataset_fails_clearly(work):
    result = work["results"]["finetune_raw"]
    assert not result["ok"] and "run `pacer-curate" in result["error"]


def test_resume_continues_the_run(work):
    _ok(work, "resume")
    checkpoints = work["out"]["pacer"] / "checkpoints"
    state = json.loads((checkpoints / "last" / "training_state" / "training_step.json").read_text())
    assert state["step"] == 5 and (checkpoints / "000003").is_dir()


def test_lerobot_train_on_an_uncurated_dataset_fails_with_a_pacer_curate_hint(work, tmp_path):
    result = lerobot_train(*train_args(work["roots"]["raw"], tmp_path / "out", "--policy.type=pacer"))
    assert result.returncode != 0
    assert "pacer.weight" in result.stderr and "run `pacer-curate" in result.stderr
    assert not (tmp_path / "out" / "checkpoints").exists()
