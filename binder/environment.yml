# Binder (mybinder.org, repo2docker): a binder/ folder takes precedence over the root environment.yml. repo2docker
# installs this file before it copies the repository, so the library itself (`pip install -e .`, which needs the
# repository) is installed by binder/postBuild, at the versions of constraints.txt, with PyTorch's CPU wheels.
name: monoindoor-lab-binder
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
