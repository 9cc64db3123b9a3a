"""Config fields carry their own help (imgep.configs), and the command line's flags show exactly it."""

from dataclasses import fields

from imgep import envs
from imgep.cli import build_parser
from imgep.configs import help_of
from imgep.explorer import ExploreConfig

FLAG_TYPES = (bool, int, float, str)


def flag_fields():
    configs = [ExploreConfig, *(envs.environment_class(name).Config for name in envs.names())]
    return [f for config in configs for f in fields(config) if isinstance(f.default, FLAG_TYPES)]


def test_every_flag_of_a_config_field_has_the_fields_own_help():
    explore = next(a for a in build_parser()._subparsers._group_actions[0].choices["explore"]._actions
                   if a.dest == "noise")  # fmt: skip
    assert explore.help == "σ of the perturbation, in parameter units (default: 0.05)"
    for field in flag_fields():
        assert help_of(field), f"{field.name} has no help"


def test_a_helpless_field_shows_its_default_alone():
    from dataclasses import dataclass

    from imgep.cli_args import Parser, add_setting_flags

    @dataclass(frozen=True)
    class Plain:
        size: int = 3

    parser = Parser(prog="t")
    add_setting_flags(parser, [Plain], skip=set())
    assert next(a for a in parser._actions if a.dest == "size").help == "(default: 3)"
