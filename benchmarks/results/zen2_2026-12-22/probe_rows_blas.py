import numpy as np, sys
from threadpoolctl import threadpool_limits

rng = np.random.default_rng(0)
shapes = [(256, 48), (256, 128), (256, 512), (256, 768)]


def padded(a, b, T):
    n = a.shape[0]
    m = max(T, -(-n // T) * T)
    if m == n:
        return a @ b
    buf = np.zeros((m, a.shape[1]))
    buf[:n] = a
    return (buf @ b)[:n]


for threads in (1, 2):
    with threadpool_limits(threads, user_api="blas"):
        for T in (1, 2, 4, 8, 16, 32):
            bad = 0
            total = 0
            for K, M in shapes:
                A = rng.normal(size=(2100, K))
                B = rng.normal(size=(K, M))
                ref = A @ B
                for n in list(range(1, 40)) + [63, 64, 65, 100, 127, 128, 129, 255, 256, 257, 512, 1000, 1024, 2048]:
                    for off in (0, 1, 5, 13):
                        got = padded(A[off : off + n], B, T)
                        total += 1
                        if not np.array_equal(got, ref[off : off + n]):
                            bad += 1
            print(f"threads={threads} T={T}: {bad}/{total} differ", flush=True)
