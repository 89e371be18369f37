# Conda environment for MonoIndoor Lab. The dependencies mirror pyproject.toml, installed at the versions of
# constraints.txt (the lock file `make lock` writes; tests/test_project.py checks all three agree). Binder uses
# binder/ instead (binder/postBuild installs the library).
name: monoindoor-lab
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - torch>=2.1
      - torchvision>=0.16
      - numpy>=1.24
      - matplotlib>=3.7
      - ipywidgets>=8.0
      - opencv-python-headless>=4.8
      - tqdm>=4.65
      - pyyaml>=6.0
      - h5py>=3.8
      - plyfile>=1.0
      - scipy>=1.10
      - pillow>=9.0
      - pytest>=7.4
      - nbval>=0.11
      - jupyterlab>=4.0
      - ipykernel>=6.25
      - nbformat>=5.9
      - nbconvert>=7.8
      - evo>=1.25
      - playwright>=1.40
      - pytest-xdist>=3.5
      - onnx>=1.15
      - onnxruntime>=1.17
      - sphinx>=8.0
      - myst-nb>=1.1
      - -c constraints.txt
      - -e .[dev]
