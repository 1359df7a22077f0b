"""Co-simulation tests in the user's CI (issue 25; docs/check.md): scenario files, acceptance
criteria, golden results compared through a tube, JUnit XML, failure artefacts, and the
pytest plugin.

Modules: :mod:`.scenario` (the TOML file, errors with file and line), :mod:`.criteria` (fit,
max_abs, rms, settles, tube, bit_equal: parsed and evaluated), :mod:`.tube` (pyfunnel),
:mod:`.golden` (golden files), :mod:`.system` (a scenario's run: ``run_scenario_system``),
:mod:`.session` (many scenarios, in parallel), :mod:`.junit`, :mod:`.artifacts` and
:mod:`.pytest_plugin`.  ``flexobs check`` (``flexobs.cli.check``) prints and exits.
"""
