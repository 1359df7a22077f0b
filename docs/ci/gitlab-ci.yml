# .gitlab-ci.yml of a project with co-simulation tests (docs/check.md): the same commands as
# github-actions.yml; GitLab shows the JUnit XML in the merge request and keeps the artefacts.
cosim:
  image: python:3.11
  variables:
    FLEXOBS_WHEEL: flexobs  # or the path or URL of a flexobs wheel
  script:
    - python -m pip install "$FLEXOBS_WHEEL" pytest
    - flexobs build --host-only --no-pythonfmu --out build
    - python make_system.py --flexobs-ssp build/flexobs-fmi2.ssp --out build/system.ssp
    - python -m pytest --junitxml=reports/cosim.xml --cosim-artifacts=reports/artifacts
  artifacts:
    when: always
    paths:
      - reports/
    reports:
      junit: reports/cosim.xml
