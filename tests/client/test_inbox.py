"""The bounded inbox on real Zenoh sessions over loopback: what waits, what is dropped, what is taken."""

import time

from vlc_client.inbox import BoundedInbox


def test_a_full_inbox_drops_and_counts_and_gives_the_rest_oldest_first(sessions):
    receiving, sending = sessions
    inbox = BoundedInbox(receiving, "vlc/test/inbox", max_queued=2)
    time.sleep(0.5)  # the subscription reaches the other peer
    for i in range(5):
        sending.put("vlc/test/inbox", str(i).encode())
    deadline = time.monotonic() + 10
    while inbox.dropped < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert inbox.dropped == 3  # nobody took any: the last three found it full
    assert inbox.get(timeout=1.0) == b"0" and list(inbox.payloads()) == [b"1"]
    assert inbox.empty() and inbox.get(timeout=0.1) is None  # nothing came: no wait past the timeout
    inbox.close()
