# .github/workflows/cosim.yml of a project with co-simulation tests (docs/check.md): installs
# flexobs from its wheel, builds the system, runs the scenario files with pytest and publishes
# the JUnit XML and the failures' artefacts.  Tested on examples/ci-project by
# tests/test_check_ci_project.py, which runs these same commands.
name: co-simulation tests
on: [push, pull_request]

jobs:
  cosim:
    runs-on: ubuntu-latest
    env:
      FLEXOBS_WHEEL: flexobs  # or the path or URL of a flexobs wheel
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Install flexobs
        run: python -m pip install "$FLEXOBS_WHEEL" pytest
      - name: Build the system (flexobs's FMUs and our own)
        run: |
          flexobs build --host-only --no-pythonfmu --out build
          python make_system.py --flexobs-ssp build/flexobs-fmi2.ssp --out build/system.ssp
      - name: Co-simulation tests
        run: python -m pytest --junitxml=reports/cosim.xml --cosim-artifacts=reports/artifacts
      - name: Publish the report and the artefacts
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: cosim-report
          path: reports/
      - name: Test summary
        if: always()
        uses: mikepenz/action-junit-report@v4
        with:
          report_paths: reports/cosim.xml
