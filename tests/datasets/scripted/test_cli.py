"""`lerobot-meat-scripted` (`lerobot_meat.datasets.scripted.cli`): a bad argument names its flag."""

import pytest

from lerobot_meat.datasets.scripted import cli


def test_bad_arguments_name_the_flag(tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli.parse_args(
            ["--task", "transfer_cube", "--dataset.root", str(tmp_path / "x"), "--cameras", "wrist"]
        )
    assert "--cameras" in capsys.readouterr().err
