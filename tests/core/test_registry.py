"""Plugin discovery with real, pip-installed throwaway plugin distributions."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from rodforesight.core.config import Component, ConfigError, load_config
from rodforesight.core.hookspecs import PluginSpec, hookimpl
from rodforesight.core.registry import DISABLE_ENV, PluginError, PluginWarning, Registry

FIXTURES = Path(__file__).parent / "fixtures"


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory) -> Path:
    """Install both fixture distributions with pip into a private site directory."""
    target = tmp_path_factory.mktemp("site")
    for name in ("demo_plugin", "broken_plugin"):
        subprocess.run(
            [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
             "--target", str(target), str(FIXTURES / name)],
            check=True,
        )
    return target


def _run(code: str, site: Path, **env: str) -> subprocess.CompletedProcess:
    full_env = {k: v for k, v in os.environ.items() if k != DISABLE_ENV}
    full_env.update(PYTHONPATH=str(site), **env)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=full_env)


LIST = (
    "import json, sys, warnings\n"
    "warnings.simplefilter('always')\n"
    "from rodforesight.core.registry import Registry, KINDS\n"
    "r = Registry()\n"
    "print(json.dumps({'entries': [e.__dict__ for k in KINDS for e in r.entries(k)],"
    " 'demo_model_imported': 'rodforesight_demo.model' in sys.modules}))\n"
)


def test_installed_plugin_is_listed_lazily_and_broken_one_is_reported(plugin_site):
    proc = _run(LIST, plugin_site)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    demo = [e for e in out["entries"] if e["name"] == "demo-persistence"]
    assert demo and demo[0]["distribution"] == "rodforesight-demo-plugin"
    assert demo[0]["kind"] == "world_models"
    assert out["demo_model_imported"] is False, "listing must not import the implementation"
    assert "rodforesight-broken-plugin" in proc.stderr and "failed to load" in proc.stderr


def test_cli_plugins_lists_third_party_entry(plugin_site):
    code = "from rodforesight.core.cli.main import main; raise SystemExit(main(['plugins']))"
    proc = _run(code, plugin_site)
    assert proc.returncode == 0, proc.stderr
    assert "demo-persistence" in proc.stdout and "rodforesight-demo-plugin" in proc.stdout


def test_selected_plugin_loads_and_works(plugin_site):
    code = (
        "import numpy as np\n"
        "from rodforesight.core.registry import Registry\n"
        "from rodforesight.core.policy import Frame\n"
        "m = Registry().create('world_models', 'demo-persistence')\n"
        "m.reset({})\n"
        "print(m.predict([Frame(None, True, np.arange(5.0))], np.zeros((8, 16, 6))).shape)\n"
    )
    proc = _run(code, plugin_site)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "(8, 17, 5)"


def test_env_var_disables_third_party_autoload(plugin_site):
    proc = _run(LIST, plugin_site, RODFORESIGHT_DISABLE_PLUGIN_AUTOLOAD="1")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert not [e for e in out["entries"] if e["distribution"] != "rodforesight"]
    assert "rodforesight-broken-plugin" not in proc.stderr


class _RuntimePlugin:
    @hookimpl
    def rodforesight_backends(self):
        return [PluginSpec("runtime-demo", "math:hypot", "a runtime registration")]


def test_runtime_registration_and_unknown_names():
    reg = Registry(autoload=False)
    reg.register(_RuntimePlugin(), "runtime", "tests")
    assert reg.load("backends", "runtime-demo")(3, 4) == 5
    with pytest.raises(PluginError, match="allowed: .*runtime-demo"):
        reg.entry("backends", "no-such-backend")
    with pytest.raises(PluginError, match="kind='gadgets' is unknown"):
        reg.entries("gadgets")


def test_plugin_with_failing_target_gives_clear_error():
    class Bad:
        @hookimpl
        def rodforesight_policies(self):
            return [PluginSpec("bad", "rodforesight_no_such_module:X")]

    reg = Registry(autoload=False)
    reg.register(Bad(), "bad", "bad-dist")
    with pytest.raises(PluginError, match="bad-dist.*failed to import"):
        reg.load("policies", "bad")


# ------------------------------------------------------------------ name clashes, typed options, hooks
CLASH_DIST = "rodforesight-clash-plugin"


@pytest.fixture(scope="module")
def clash_site(tmp_path_factory) -> Path:
    """The clash fixture distribution (a backend named ``cosserat``, a material, a command), pip-installed."""
    target = tmp_path_factory.mktemp("clash-site")
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--target", str(target), str(FIXTURES / "clash_plugin")],
        check=True,
    )
    return target


CLASH = (
    "import json, warnings\n"
    "warnings.simplefilter('always')\n"
    "from rodforesight.core.config import load_config, validate_components\n"
    "from rodforesight.core.registry import Registry, PluginWarning\n"
    "r = Registry()\n"
    "with warnings.catch_warnings(record=True) as w:\n"
    "    warnings.simplefilter('always')\n"
    "    plain = r.entry('backends', 'cosserat')\n"
    "    r.entry('backends', 'cosserat')\n"
    "qualified = r.entry('backends', '" + CLASH_DIST + ":cosserat')\n"
    "cfg = load_config(overrides=['backend.type=\"" + CLASH_DIST + ":cosserat\"', 'backend.options.stiffness=2'])\n"
    "validate_components(cfg, r)\n"
    "b = r.create_from('backends', cfg.backend, slot='backend', task=None)\n"
    "print(json.dumps({'plain': plain.distribution, 'qualified': qualified.distribution,\n"
    "                  'built': type(b).__name__, 'options': b.options,\n"
    "                  'warnings': [str(x.message) for x in w if issubclass(x.category, PluginWarning)]}))\n"
)


def test_third_party_cannot_shadow_a_builtin_silently(clash_site):
    proc = _run(CLASH, clash_site)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["plain"] == "rodforesight", "the built-in must win an unqualified name"
    assert out["qualified"] == CLASH_DIST
    assert out["built"] == "ImpostorBackend" and out["options"] == {"stiffness": 2.0}
    assert len(out["warnings"]) == 1, "one warning per clash, not per lookup"
    assert "'rodforesight'" in out["warnings"][0] and CLASH_DIST in out["warnings"][0]
    assert f'type = "{CLASH_DIST}:cosserat"' in out["warnings"][0]


def test_cli_rejects_bad_option_of_a_third_party_plugin_and_lists_clash(clash_site):
    code = ("from rodforesight.core.cli.main import main\n"
            "raise SystemExit(main(['config', 'show', '--set', 'backend.type=\"clash-typed\"', "
            "'--set', 'backend.options.stiffness=-1']))")
    proc = _run(code, clash_site)
    assert proc.returncode == 2
    assert "stiffness=-1" in proc.stderr and "must be > 0" in proc.stderr and "Traceback" not in proc.stderr
    code = "from rodforesight.core.cli.main import main; raise SystemExit(main(['plugins']))"
    proc = _run(code, clash_site)
    assert proc.returncode == 0, proc.stderr
    assert f"{CLASH_DIST}:cosserat" in proc.stdout and "clash_alloy" in proc.stdout


def test_plugin_command_is_added_and_runs_and_cannot_replace_a_builtin(clash_site):
    code = ("import warnings\nwarnings.simplefilter('always')\n"
            "from rodforesight.core.cli.main import main\n"
            "raise SystemExit(main(['clash-hello', '--name', 'rod']))")
    proc = _run(code, clash_site)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "hello rod from rodforesight-clash-plugin"
    assert "'plugins'" in proc.stderr and CLASH_DIST in proc.stderr, "the shadowing command is reported"
    code = "from rodforesight.core.cli.main import main; raise SystemExit(main(['plugins', '--json']))"
    proc = _run(code, clash_site)
    assert proc.returncode == 0 and proc.stdout.lstrip().startswith("["), "the built-in plugins command stays"


def test_plugin_material_is_usable_by_cases_and_builtin_name_is_kept(clash_site):
    code = (
        "import warnings\nwarnings.simplefilter('always')\n"
        "from rodforesight.core.config import RunConfig\n"
        "from rodforesight.core.cases import InsertionCase\n"
        "task = RunConfig().task\n"
        "c = InsertionCase.from_dict({'id': 'a', 'material': 'clash_alloy', 'diameter_mm': 4.0, 'grasp': 0,\n"
        "    'hole_offset_mm': [0, 0, 0], 'initial': {'x_mm': 0, 'z_mm': 0, 'd_mm': -70, 'theta_x_deg': 0,\n"
        "    'theta_z_deg': 0}, 'seed': 0}, materials=task.material_names())\n"
        "print(task.material(c.material).young, task.material('aisi304').young)\n"
    )
    proc = _run(code, clash_site)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["110000000000.0", "193000000000.0"]
    assert "'aisi304'" in proc.stderr and "built-in" in proc.stderr


# ------------------------------------------------------------- runtime registrations (no pip needed)
@dataclass(frozen=True)
class _GainOptions:
    gain: float = 0.5
    steps: int = 3

    def __post_init__(self) -> None:
        if not 0 < self.gain <= 1:
            raise ValueError(f"gain={self.gain!r} must lie in (0, 1]")


class _Policy:
    def __init__(self, spec=None, **options):
        self.options = options


class _TypedPlugin:
    @hookimpl
    def rodforesight_policies(self):
        return [
            PluginSpec("typed-s2", f"{__name__}:_Policy", "stage 2 with options",
                       options=f"{__name__}:_GainOptions", role="stage2"),
            PluginSpec("loose", f"{__name__}:_Policy", "no options class, no role"),
        ]


@pytest.fixture
def typed_registry() -> Registry:
    reg = Registry(autoload=False)
    reg.register(_TypedPlugin(), "typed", "typed-dist")
    return reg


def test_create_from_validates_options_and_builds(typed_registry):
    pol = typed_registry.create_from("policies", Component("typed-s2", {"gain": 1, "steps": 4}), slot="stage2")
    assert pol.options == {"gain": 1.0, "steps": 4}
    with pytest.raises(ConfigError, match=r"unknown field 'stage2\.options\.gian'; allowed: gain, steps"):
        typed_registry.create_from("policies", Component("typed-s2", {"gian": 1}), slot="stage2")
    with pytest.raises(ConfigError, match=r"stage2\.options\.steps=2\.5 must be an integer"):
        typed_registry.create_from("policies", Component("typed-s2", {"steps": 2.5}), slot="stage2")
    with pytest.raises(ConfigError, match=r"stage2\.options\.gain=3\.0 must lie in \(0, 1\]"):
        typed_registry.create_from("policies", Component("typed-s2", {"gain": 3}), slot="stage2")


def test_role_check_names_slot_plugin_and_role(typed_registry):
    with pytest.raises(ConfigError, match=r"stage1\.type='typed-s2': policy 'typed-s2' \(typed-dist\) has role "
                                          r"stage2, but the stage1 slot needs a stage1 plugin"):
        typed_registry.create_from("policies", Component("typed-s2"), slot="stage1")
    assert typed_registry.create_from("policies", "loose", slot="stage1").options == {}


def test_builtin_plugins_all_declare_options_and_roles():
    reg = Registry(autoload=False)
    for kind in ("backends", "policies", "world_models", "perception", "selectors"):
        for e in reg.entries(kind):
            assert e.role, f"{kind} {e.name} declares no role"
            if e.role != ("wrapper",):
                assert reg.options_class(kind, e.name) is not None, f"{kind} {e.name} names no options class"


def test_undeclared_options_pass_with_a_warning(typed_registry):
    cfg = load_config(overrides=['stage2.type="loose"', "stage2.options.anything=1"])
    with pytest.warns(PluginWarning, match="not validated"):
        typed_registry.validate("policies", cfg.stage2, slot="stage2", role="stage2")


class _Clash:
    def __init__(self, name: str) -> None:
        self.name = name

    @hookimpl
    def rodforesight_backends(self):
        return [PluginSpec(self.name, "math:hypot", "clash")]


def test_runtime_clash_with_builtin_warns_and_two_third_parties_must_be_qualified():
    reg = Registry(autoload=False)
    reg.register(_Clash("cosserat"), "c1", "dist-one")
    with pytest.warns(PluginWarning, match="built-in is used"):
        assert reg.entry("backends", "cosserat").distribution == "rodforesight"
    assert reg.entry("backends", "dist_one:cosserat").distribution == "dist-one", "names are normalised"
    reg.register(_Clash("twin"), "t1", "dist-one")
    reg.register(_Clash("twin"), "t2", "dist-two")
    with pytest.raises(PluginError, match=r"several distributions \(dist-one, dist-two\).*dist-one:twin"):
        reg.entry("backends", "twin")
    assert reg.entry("backends", "dist-two:twin").distribution == "dist-two"
    with pytest.raises(PluginError, match="not registered by distribution 'dist-three'"):
        reg.entry("backends", "dist-three:twin")


class _Commands:
    class Echo:
        def register(self, sub):
            p = sub.add_parser("echo-test")
            p.add_argument("word")
            p.set_defaults(func=lambda a: print(a.word) or 0)

    @hookimpl
    def rodforesight_commands(self):
        return [self.Echo()]


def test_runtime_plugin_command_runs(capsys):
    import argparse

    from rodforesight.core.cli.main import add_plugin_commands

    reg = Registry(autoload=False)
    reg.register(_Commands(), "cmds", "cmd-dist")
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    assert add_plugin_commands(sub, reg) == ["echo-test"]
    args = parser.parse_args(["echo-test", "ping"])
    assert args.func(args) == 0
    assert capsys.readouterr().out.strip() == "ping"
