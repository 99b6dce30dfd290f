"""The project's seeded generator, xoshiro256** seeded by SplitMix64, bit-exact
with `body/src/rng.rs`, and the Fisher–Yates shuffle of
`labeler/src/cases.rs`."""

import math

MASK = (1 << 64) - 1


def _rotl(x: int, k: int) -> int:
    return ((x << k) | (x >> (64 - k))) & MASK


def splitmix64(x: int) -> int:
    """One round of SplitMix64."""
    x = (x + 0x9E3779B97F4A7C15) & MASK
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & MASK
    return x ^ (x >> 31)


class Rng:
    """Deterministic pseudo-random numbers; different `stream`s of one seed
    are independent."""

    __slots__ = ("s",)

    def __init__(self, seed: int, stream: int) -> None:
        x = (seed & MASK) ^ (((stream & MASK) * 0xD1B54A32D192ED03) & MASK)
        s = []
        for _ in range(4):
            x = splitmix64(x)
            s.append(x)
        self.s = s

    def next_u64(self) -> int:
        """64 random bits."""
        s = self.s
        result = (_rotl((s[1] * 5) & MASK, 7) * 9) & MASK
        t = (s[1] << 17) & MASK
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = _rotl(s[3], 45)
        return result

    def unit(self) -> float:
        """Uniform in [0, 1)."""
        return float(self.next_u64() >> 11) * (1.0 / float(1 << 53))

    def range(self, lo: float, hi: float) -> float:
        """Uniform in [lo, hi)."""
        return lo + (hi - lo) * self.unit()

    def below(self, n: int) -> int:
        """Uniform integer in 0..n (n > 0)."""
        return int(self.unit() * float(n)) % max(n, 1)

    def normal(self) -> float:
        """Standard normal (Box–Muller)."""
        u = max(self.unit(), 1e-300)
        v = self.unit()
        return math.sqrt(-2.0 * math.log(u)) * math.cos(math.tau * v)

    def chance(self, p: float) -> bool:
        """True with probability p."""
        return self.unit() < p


def shuffle(v: list, rng: Rng) -> None:
    """Fisher–Yates in place, as `labeler::cases::shuffle`."""
    for i in range(len(v) - 1, 0, -1):
        j = rng.below(i + 1)
        v[i], v[j] = v[j], v[i]
