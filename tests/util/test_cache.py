import threading

import pytest

from catamap.util.cache import LRUCache


def test_least_recently_used_goes_first():
    c = LRUCache(2)
    c.put("a", 1)
    c.put("b", 2)
    assert c.get("a") == 1          # a is now the most recent
    c.put("c", 3)                   # so b goes
    assert "b" not in c and c.get("a") == 1 and c.get("c") == 3 and len(c) == 2


def test_get_or_builds_once_per_key():
    calls = []
    c = LRUCache(4)
    for _ in range(3):
        assert c.get_or("k", lambda: calls.append(1) or 42) == 42
    assert len(calls) == 1
    c.clear()
    assert len(c) == 0 and c.get("k") is None


def test_threads_share_it_without_losing_the_bound():
    c = LRUCache(8)

    def work(base):
        for i in range(500):
            c.get_or((base, i % 20), lambda i=i: i)

    ts = [threading.Thread(target=work, args=(b,)) for b in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert len(c) <= 8


def test_size_must_be_positive():
    with pytest.raises(ValueError, match="size"):
        LRUCache(0)
