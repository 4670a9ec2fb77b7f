"""`lerobot_meat.experiments.power`: variance components and seed counts against hand-computed values."""

import pytest

from lerobot_meat.experiments.power import seed_spread, seeds_needed


def test_between_seed_variance_removes_the_episode_noise():
    # Rates 0.2 and 0.4 over 50 episodes: sample variance 0.02; binomial part mean(p(1-p)) / 50 = 0.2 / 50.
    spread = seed_spread("act", [0.2, 0.4], 50)
    assert spread.mean == pytest.approx(0.3)
    assert spread.episode_var == pytest.approx((0.16 + 0.24) / 2)
    assert spread.between_seed_var == pytest.approx(0.02 - 0.2 / 50)
    # Identical rates: all spread is episode noise, the between-seed variance is floored at 0.
    assert seed_spread("x", [0.3, 0.3, 0.3], 50).between_seed_var == 0.0


def test_seeds_needed_matches_the_normal_approximation():
    a = seed_spread("a", [0.2, 0.4], 50)
    b = seed_spread("b", [0.3, 0.5], 50)
    per_seed = a.seed_var(50) + b.seed_var(50)
    # z(0.975) + z(0.8) = 1.95996 + 0.84162 = 2.80158
    assert seeds_needed(a, b, 0.10) == int(-(-(2.80158**2) * per_seed // 0.01))
    assert seeds_needed(a, b, 0.05) > seeds_needed(a, b, 0.10)
    # power 0.5: the interval's half-width alone
    assert seeds_needed(a, b, 0.10, power=0.5) < seeds_needed(a, b, 0.10)
    with pytest.raises(ValueError, match="at least 2 seeds"):
        seed_spread("a", [0.2], 50)
    with pytest.raises(ValueError, match="difference must be > 0"):
        seeds_needed(a, b, 0.0)


def test_the_seeds_command_sizes_every_pair(capsys):
    from lerobot_meat.experiments.cli import main

    rates = {"act": [0.24, 0.16, 0.10, 0.28], "meat": [0.34, 0.24, 0.22, 0.28]}
    argv = ["seeds", f"--rates={rates}", "--episodes=50"]  # a Python dict is YAML's flow mapping too
    assert main(argv) == 0
    a, b = seed_spread("act", rates["act"], 50), seed_spread("meat", rates["meat"], 50)
    expected = [seeds_needed(b, a, d, 50, power=p) for d in (0.05, 0.10) for p in (0.5, 0.8)]
    assert (
        f"| meat | act | {expected[0]} / {expected[1]} | {expected[2]} / {expected[3]} |"
        in capsys.readouterr().out
    )
    # --compare picks the pairs (here the reverse one), --difference the differences sized
    assert main([*argv, "--compare=[[act, meat]]", "--difference=[10]"]) == 0
    out = capsys.readouterr().out
    assert "| model | reference | 10 pp |" in out and "| meat | act |" not in out
    assert f"| act | meat | {seeds_needed(a, b, 0.10, 50, power=0.5)} / " in out

    def refused(*flags: str) -> str:
        assert main(["seeds", *flags]) == 2
        return capsys.readouterr().err

    assert "--rates.act.1: Couldn't parse 'x' into a float" in refused(
        "--rates={act: [0.2, x]}", "--episodes=50"
    )
    assert "--rates needs --episodes" in refused("--rates={act: [0.2, 0.3]}")
    assert "seeds needs --plan or --rates" in refused("--episodes=50")
    assert "seeds needs --plan or --rates" in refused("--plan=plan.yaml", "--rates={act: [0.2, 0.3]}")
    assert "--difference must be a non-empty list of positive pp" in refused(*argv[1:], "--difference=[0]")
    error = refused("--rates={act: [0.2, 0.3]}", "--episodes=50", "--compare=[[meat, act]]")
    assert error == "lerobot-meat-experiment seeds: error: --compare names ['meat'], which have no rates: " \
        "pairs of ['act']\n"  # fmt: skip


def test_the_seeds_command_leaves_out_models_with_one_seed_unless_compared(capsys):
    from lerobot_meat.experiments.cli import main

    rates = {"act": [0.24, 0.16, 0.10], "meat": [0.34, 0.24, 0.22], "meat_aux_free": [0.30]}
    argv = ["seeds", f"--rates={rates}", "--episodes=50"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "left out until they have 2 seeds: ['meat_aux_free']" in captured.err
    assert "| meat | act |" in captured.out and "| meat_aux_free |" not in captured.out
    assert main([*argv, "--compare=[[meat_aux_free, act]]"]) == 2
    assert "meat_aux_free: the spread between seeds needs at least 2 seeds, got 1" in capsys.readouterr().err
    # the reference itself has one seed: no pair is left, the spreads of the others are still sized
    assert main(["seeds", "--rates={act: [0.3], meat: [0.2, 0.3]}", "--episodes=50"]) == 0
    captured = capsys.readouterr()
    assert "| meat | 2 |" in captured.out and "| act |" not in captured.out
    assert main(["seeds", "--rates={act: [0.3], meat: [0.2]}", "--episodes=50"]) == 2
    assert "no model has 2 seeds yet" in capsys.readouterr().err
