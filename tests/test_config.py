"""Every config combination composes and validates; bad values fail early with a clear message."""

from __future__ import annotations

import itertools

import pytest
from hydra.errors import ConfigCompositionException, MissingConfigException
from omegaconf import OmegaConf

from absmask_rl.envs.lockstep import make_batch
from absmask_rl.envs.tasks import TaskSpec, presets
from absmask_rl.run.cli import config_errors, unknown_choices
from absmask_rl.run.config import ConfigError, compose, device_error, validate
from absmask_rl.run.train import train
from tests.conftest import CONF, compose_config, run_without_traceback

TASKS = sorted(p.stem for p in (CONF / "task").glob("*.yaml"))
MASKS = sorted(p.stem for p in (CONF / "mask").glob("*.yaml"))
DISTRACTORS = sorted(p.stem for p in (CONF / "distractors").glob("*.yaml"))
ALGOS = sorted(p.stem for p in (CONF / "algo").glob("*.yaml"))


def test_the_twelve_tasks_of_the_paper_are_there():
    assert TASKS == sorted(
        [
            "walker-walk",
            "walker-run",
            "cheetah-run",
            "hopper-hop",
            "hopper-stand",
            "finger-spin",
            "finger-turn_easy",
            "finger-turn_hard",
            "fish-swim",
            "fish-upright",
            "reacher-hard",
            "swimmer-swimmer6",
        ]
    )
    assert MASKS == ["actor", "critic", "group_lasso", "madi", "none", "separate", "shared", "stg"]


@pytest.mark.slow
@pytest.mark.parametrize("algo", ALGOS)
def test_every_combination_composes_and_validates(algo):
    """Every task and every distractor family with every mask (validation reads no task into a
    family's checks, so the task x family product would compose the same checks again)."""
    pairs = [(task, "paper") for task in TASKS] + [("cheetah-run", d) for d in DISTRACTORS]
    for (task, distractors), mask in itertools.product(pairs, MASKS):
        if algo == "ppo" and mask in ("madi", "stg", "group_lasso"):
            continue  # rejected, see below, tests/algos/test_stochastic_gates.py and test_group_lasso.py
        cfg = compose_config([f"algo={algo}", f"task={task}", f"mask={mask}", f"distractors={distractors}"])
        validate(cfg)
        assert cfg.task.name == task and cfg.mask.mode == mask
        assert cfg.total_frames == cfg.algo.total_frames


def test_defaults_follow_the_paper():
    cfg = compose_config()
    assert cfg.algo.name == "sac" and cfg.mask.mode == "critic"
    assert cfg.logger.backend == "wandb" and cfg.logger.mode == "offline"
    assert (cfg.distractors.n_controllable, cfg.distractors.n_uncontrollable) == (20, 20)
    table_c1 = {
        "actor_lr": 3e-4,
        "critic_lr": 1e-3,
        "tau": 0.005,
        "batch_size": 256,
        "learning_starts": 10_000,
        "gamma": 0.99,
        "max_grad_norm": 10,
        "total_frames": 1_000_000,
        "hidden_sizes": [256, 256],
    }
    assert {k: cfg.algo[k] for k in table_c1} == table_c1
    scales = {t: compose_config([f"task={t}"]).task.velocity_scale for t in TASKS}
    assert scales.pop("cheetah-run") == 20 and scales.pop("walker-walk") == 60
    assert set(scales.values()) == {1}


@pytest.mark.parametrize("group,choice", [("task", "walker-crawl"), ("mask", "both"), ("algo", "ddpg")])
def test_unknown_choice_lists_the_available_ones(group, choice):
    with pytest.raises((MissingConfigException, ConfigCompositionException)) as err:
        compose_config([f"{group}={choice}"])
    assert choice in str(err.value)


@pytest.mark.parametrize(
    "override,key",
    [
        ("distractors.n_controllable=-1", "distractors.n_controllable"),
        ("distractors.n_uncontrollable=-3", "distractors.n_uncontrollable"),
        ("mask.temperature=0", "mask.temperature"),
        ("mask.temperature=-2", "mask.temperature"),
        ("total_frames=5000", "total_frames"),
        ("mask.lr=-1", "mask.lr"),
        ("eval.interval=0", "eval.interval"),
        ("eval.interval=sometimes", "eval.interval"),
        ("eval.episodes=0", "eval.episodes"),
        ("algo.batch_size=0", "algo.batch_size"),
        ("algo.gamma=1.5", "algo.gamma"),
        ("device=tpu", "device"),
        ("logger.mode=sometimes", "logger.mode"),
        ("distractors.bias_low=3", "distractors.bias_low"),
        ("num_threads=0", "num_threads"),
        ("algo.policy_delay=0", "algo.policy_delay"),
        ("task.velocity_scale=0", "task.velocity_scale"),
        ("algo.family=offline", "algo.family"),
        ("algo.num_minibatches=7", "algo.num_minibatches"),
        ("algo.gae_lambda=2", "algo.gae_lambda"),
        ("batch_seeds=0", "batch_seeds"),
        ("batch_seeds=2.5", "batch_seeds"),
        ("batch_seeds=many", "batch_seeds"),
        ("precision=fp16", "precision"),
        ("eval.video=maybe", "eval.video"),  # yes/no are YAML 1.1 booleans
        ("eval.video_every=0", "eval.video_every"),
        ("compile=maybe", "compile"),
        ("compile_mode=fast", "compile_mode"),
    ],
)
def test_bad_values_name_the_key_and_value(override, key):
    algo = {"algo.policy_delay": "td3", "algo.num_minibatches": "ppo", "algo.gae_lambda": "ppo"}.get(
        key, "sac"
    )
    with pytest.raises(ConfigError) as err:  # a wrong type while composing, a bad value after
        validate(compose(CONF, [f"algo={algo}", override]))
    value = override.split("=", 1)[1]
    assert key in str(err.value) and value in str(err.value)


def test_cuda_graphs_need_a_cuda_device():
    cfg = compose_config(["compile=true", "compile_mode=reduce-overhead"])
    with pytest.raises(ConfigError, match=r"compile_mode='reduce-overhead' is invalid: uses CUDA graphs"):
        validate(cfg)
    validate(compose_config(["compile=true", "compile_mode=max-autotune-no-cudagraphs"]))


def test_ppo_defaults_to_the_papers_shared_mask_and_training_returns():
    cfg = compose_config(["algo=ppo"])
    assert (cfg.mask.mode, cfg.eval.source, cfg.total_frames) == ("shared", "training_episodes", 3_000_000)
    cfg = compose_config(["algo=ppo", "mask=critic", "eval=default"])
    assert (cfg.mask.mode, cfg.eval.source) == ("critic", "eval_env")
    a = compose_config(["algo=ppo"]).algo
    table_c2 = {
        "frames_per_batch": 2000,
        "num_minibatches": 40,
        "epochs": 10,
        "lr": 3e-4,
        "max_grad_norm": 0.5,
        "gae_lambda": 0.95,
        "gamma": 0.99,
        "clip_epsilon": 0.2,
        "entropy_coeff": 0.0,
        "critic_coeff": 0.5,
    }
    assert {k: a[k] for k in table_c2} == table_c2
    t = compose_config(["algo=td3"]).algo
    table_c3 = {
        "learning_starts": 25_000,
        "actor_lr": 3e-4,
        "critic_lr": 3e-4,
        "policy_delay": 2,
        "target_noise": 0.2,
        "target_noise_clip": 0.5,
        "exploration_noise": 0.1,
        "buffer_size": 1_000_000,
    }
    assert {k: t[k] for k in table_c3} == table_c3 and t.max_grad_norm is None


def test_unknown_choice_message_lists_choices():
    with pytest.raises((MissingConfigException, ConfigCompositionException)) as err:
        compose_config(["mask=both"])
    message = str(err.value)
    assert all(choice in message for choice in ("critic", "actor", "separate", "shared", "none"))


def test_every_algorithm_takes_seed_batches_and_zero_seeds_is_a_clear_error():
    for algo in ("sac", "td3", "ppo"):
        validate(compose_config([f"algo={algo}", "batch_seeds=10"]))
    with pytest.raises(ConfigError, match=r"batch_seeds=0 is invalid"):
        validate(compose_config(["algo=ppo", "batch_seeds=0"]))


def test_a_device_is_cpu_cuda_or_cuda_n_and_one_this_machine_has():
    """The format first (``cuda:x`` would otherwise reach torch), then what the machine has."""
    import torch

    for bad in ("tpu", "cuda:x", "cuda:", "cpu:0", "cudafoo"):
        assert device_error(bad) == "must be 'cpu', 'cuda' or 'cuda:N'", bad
    assert device_error("cpu") is None
    if torch.cuda.is_available():
        n = torch.cuda.device_count()
        assert device_error("cuda") is None and device_error(f"cuda:{n - 1}") is None
        assert device_error(f"cuda:{n}") == f"this machine has {n} CUDA device(s)"
    else:
        assert device_error("cuda:0") == "CUDA is not available on this machine"


def test_ppo_refuses_bf16_and_takes_auto_which_gives_it_fp32():
    with pytest.raises(ConfigError, match=r"precision='bf16' is invalid: is for SAC's and TD3's updates"):
        validate(compose_config(["algo=ppo", "precision=bf16"]))
    validate(compose_config(["algo=ppo", "precision=auto"]))


@pytest.mark.slow
def test_ppo_with_precision_auto_trains_and_records_fp32_on_any_machine(tmp_path):
    ppo = ["algo=ppo", "algo.frames_per_batch=300", "algo.num_minibatches=3", "algo.epochs=2"]
    train(compose_config([*ppo, "task=cartpole-balance", "total_frames=300", "precision=auto"]), tmp_path)
    assert OmegaConf.load(tmp_path / "config.yaml").precision == "fp32"


def test_madi_is_rejected_for_ppo_with_a_clear_error():
    with pytest.raises(ConfigError, match=r"mask='madi' is invalid: is for SAC and TD3 .*not algo=ppo"):
        validate(compose_config(["algo=ppo", "mask=madi"]))


@pytest.mark.parametrize(
    "override,key",
    [
        ("mask.hidden_sizes=[0]", "mask.hidden_sizes"),
        ("mask.hidden_sizes=64", "mask.hidden_sizes"),
        ("mask.activation=gelu", "mask.activation"),
        ("mask.lr=0", "mask.lr"),
    ],
)
def test_bad_madi_values_name_the_key_and_value(override, key):
    with pytest.raises(ConfigError) as err:
        validate(compose_config(["algo=td3", "mask=madi", override]))
    assert key in str(err.value) and override.split("=", 1)[1] in str(err.value)


def test_madi_defaults():
    cfg = compose_config(["mask=madi"])
    validate(cfg)
    assert list(cfg.mask.hidden_sizes) == [64, 64] and cfg.mask.activation == "relu" and cfg.mask.lr is None


def test_video_needs_an_evaluation_env():
    with pytest.raises(ConfigError, match=r"eval.video=True is invalid: needs eval.source=eval_env"):
        validate(compose_config(["algo=ppo", "eval=training", "eval.video=true"]))


@pytest.mark.parametrize(
    "args,message",
    [
        (["distractors=brownian"], "distractors=brownian is not a preset; allowed: gaussian, integrated"),
        (["-m", "distractors=paper,randomwalk"], "(did you mean random_walk?)"),
        (["distractors=ou", "distractors.theta_low=0"], "distractors.theta_low=0 is invalid"),
        (["task=quadrupd-run"], "task=quadrupd-run is not a preset (did you mean quadruped-run or"),
        (["task=gym", "task.id=CartPole-v1"], "task.id='CartPole-v1' has the action space Discrete(2)"),
        (["task=gym"], "task.id is missing: task=gym needs task.id="),
    ],
)
@pytest.mark.slow
def test_a_bad_family_or_task_is_one_line_and_exit_2_before_any_env(tmp_path, args, message):
    proc = run_without_traceback([*args, f"hydra.run.dir={tmp_path / 'run'}"], tmp_path, timeout=120)
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert not (tmp_path / "run" / "config.yaml").exists()


@pytest.mark.parametrize("name", sorted(presets(skip=[p.stem for p in (CONF / "task").glob("*.yaml")])))
def test_every_task_name_composes_and_validates(name):
    cfg = compose_config([f"task={name}", *(["task.id=Pendulum-v1"] if name == "gym" else [])])
    if name.startswith("lqr-"):  # no time limit of its own: refused until task.time_limit is set
        with pytest.raises(ConfigError, match=f"{name} has no time limit"):
            validate(cfg)
        cfg = compose_config([f"task={name}", "task.time_limit=20"])
    validate(cfg)
    assert cfg.task.name == ("Pendulum-v1" if name == "gym" else name)


def test_an_lqr_task_runs_with_the_time_limit_it_is_given():
    cfg = compose_config(["task=lqr-lqr_2_1", "task.time_limit=0.3"])
    env = make_batch(TaskSpec.from_config(OmegaConf.to_container(cfg.task, resolve=True)), [0])
    assert env.max_episode_steps == 10  # 0.3 s at lqr's 0.03 s control timestep


def test_unknown_choices_are_found_in_sweeps_and_plus_groups_with_the_closest_preset():
    errors = unknown_choices(["-m", "distractors=paper,randomwalk", "+experiment=nope", "seed=1,2"], CONF)
    assert errors == [
        "distractors=randomwalk is not a preset (did you mean random_walk?); allowed: "
        + ", ".join(sorted(p.stem for p in (CONF / "distractors").glob("*.yaml"))),
        "experiment=nope is not a preset; allowed: "
        + ", ".join(sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))),
    ]
    assert unknown_choices(["distractors=ou", "task=cheetah-run", "hydra/launcher=basic"], CONF) == []


def test_unknown_keys_are_one_line_with_the_closest_keys_and_the_choices_they_lack():
    assert config_errors(["foo=1"], CONF) == [
        "foo is not a config key; absmask-run --cfg job lists every key"
    ]
    (gama,) = config_errors(["algo.gama=0.5", "mask.temperature=2"], CONF)
    assert gama.startswith("algo.gama is not a config key (did you mean algo.gamma")
    assert config_errors(["+bar=2", "mask.temperature=2"], CONF) == []  # +bar adds a key on purpose
    (swept,) = config_errors(["-m", "algo=sac,td3", "algo.policy_delay=3"], CONF)
    assert swept.startswith("algo.policy_delay is not a config key with algo=sac;")  # TD3's only
    assert config_errors(["+method=dbc", "aux.bisim_coef=1"], CONF) == []
    gym = ["task=gym", "task.id=Hopper-v5", "distractors=ou", "distractors.theta_low=0.1"]
    assert config_errors(gym, CONF) == []
    (typo,) = config_errors(["distractors=ou", "distractors.theta_lo=0.1"], CONF)  # an open group: the kinds'
    assert typo.startswith("distractors.theta_lo is not a config key of distractors.controllable=linear or")
    assert "(did you mean distractors.theta_low" in typo


@pytest.mark.slow
def test_an_unknown_key_is_one_line_exit_2_and_leaves_no_directory(tmp_path):
    proc = run_without_traceback(["foo=1", f"hydra.run.dir={tmp_path / 'job'}"], tmp_path)
    assert proc.returncode == 2 and proc.stderr.strip().splitlines() == [
        "error: foo is not a config key; absmask-run --cfg job lists every key"
    ]
    assert not (tmp_path / "job").exists() and not (tmp_path / "outputs").exists()
