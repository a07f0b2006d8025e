"""What a process costs, read from /proc: a child that burns CPU on two threads and holds memory."""

import subprocess
import sys
import time

from vlc_trainer.bench.proc import cpu_seconds, rss_bytes

CHILD = """
import sys, threading, time
hold = bytearray(300 * 2**20)           # 300 MiB, touched so that it is resident
for i in range(0, len(hold), 4096):
    hold[i] = 1
def burn(seconds):                        # this thread's own CPU time: the other's does not count
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        pass
worker = threading.Thread(target=burn, args=(0.4,))
worker.start()
burn(0.4)
worker.join()
print("ready", flush=True)
sys.stdin.read()                          # idle until the test is done
"""


def test_a_processes_cpu_seconds_count_its_threads_and_its_memory_what_it_holds():
    child = subprocess.Popen([sys.executable, "-c", CHILD], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        used = cpu_seconds(child.pid)
        assert used is not None and used >= 0.4  # at least the main thread's burn (the ended worker is not counted)
        time.sleep(0.3)
        assert cpu_seconds(child.pid) - used < 0.1  # idle now: nothing more
        assert rss_bytes(child.pid) > 300 * 2**20
    finally:
        child.communicate("")
    assert cpu_seconds(child.pid) is None  # gone
