# @package _global_
# The paper's full settings: the task file's values as they are (GPU-sized training).
# python examples/dadp/dadp.py preset=paper task=maze2d-large
