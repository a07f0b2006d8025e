"""--device as a torch.device, with errors a user can act on (and the server's exit 2 for them)."""

import subprocess
import sys

import pytest
import torch

from vlc_service.devices import torch_device

NO_CUDA = pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a CUDA device")


def test_cpu_is_a_device_and_a_made_up_name_is_refused_with_the_choices():
    assert torch_device("cpu") == torch.device("cpu")
    with pytest.raises(ValueError, match="--device 'gpu' is not a torch device.*use cpu, cuda or cuda:N"):
        torch_device("gpu")


@NO_CUDA
def test_cuda_without_a_cuda_device_is_refused_naming_this_torch():
    with pytest.raises(
        ValueError, match=r"--device cuda:1: this torch \(.*\) sees no CUDA device here; use --device cpu"
    ):
        torch_device("cuda:1")


@pytest.mark.slow
@NO_CUDA
def test_the_server_asked_for_cuda_on_a_cpu_machine_exits_2_with_that_message():
    done = subprocess.run([sys.executable, "-m", "vlc_service.server.cli", "--device", "cuda", "--duration-s", "1",
                           "--listen", "tcp/127.0.0.1:0"], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 2, done.stderr[-2000:]
    assert "vlc-server: error: --device cuda: this torch" in done.stderr and "Traceback" not in done.stderr
