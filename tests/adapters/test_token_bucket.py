"""The token bucket alone (the KVH decoder's tests drive it through floods and stalls)."""

from __future__ import annotations

from adapters.token_bucket import TokenBucket


def test_first_contact_holds_the_stall_credit_and_reset_restores_it() -> None:
    b = TokenBucket(200.0, 1.1, burst_s=0.5, stall_s=3.0)
    assert sum(b.take(5.0) for _ in range(700)) == 600  # 3 s at 200 Hz, all at once
    assert not b.take(5.0)
    b.reset()
    assert b.take(5.0) and b.tokens == 599.0


def test_steady_frames_at_the_rate_all_pass_and_a_flood_is_cut() -> None:
    b = TokenBucket(100.0, 1.1, burst_s=0.5, stall_s=3.0)
    assert all(b.take(i / 100.0) for i in range(1000))
    # ten times the rate for a second, after the first-contact credit is long spent
    passed = sum(b.take(10.0 + i / 1000.0) for i in range(1000))
    assert passed <= 50 + 1.1 * 100.0 + 2
