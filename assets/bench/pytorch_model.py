"""PyTorch eager baseline for `selfsense bench model`.

Builds the same network as selfsense (torchvision resnet18 with a 19-feature
fc, then the paper's or the reference code's head), on the CPU with the
given thread count (or on a CUDA device with `--device cuda`, where each
timed step ends with a synchronisation so that it counts the GPU's work),
and measures what the Rust side measures: inference latency at batch 1,
inference throughput at batch 64, training samples/s at batch 64 (forward,
cross-entropy, backward, Adam step). Prints one JSON line.

Usage: pytorch_model.py --arch paper|reference-code --size 224 --threads 1 --seconds 5 [--device cuda]
"""

import argparse
import json
import time

import torch
import torch.nn as nn
import torchvision


class SelfNet(nn.Module):
    def __init__(self, arch: str):
        super().__init__()
        self.backbone = torchvision.models.resnet18(num_classes=19)
        self.arch = arch
        if arch == "paper":
            self.fc0 = nn.Linear(51, 76)
            self.fc1 = nn.Linear(95, 32)
            self.fc2 = nn.Linear(32, 2)
        else:
            self.fc1 = nn.Linear(70, 50)
            self.fc2 = nn.Linear(50, 2)

    def forward(self, images, proprio):
        seen = self.backbone(images)
        felt = torch.relu(self.fc0(proprio)) if self.arch == "paper" else proprio
        return self.fc2(torch.relu(self.fc1(torch.cat([seen, felt], 1))))


def synchronised(step, device: str):
    """`step`, then waiting for the device to finish it."""
    if device == "cpu":
        return step

    def run():
        step()
        torch.cuda.synchronize()

    return run


def rate(seconds: float, step) -> float:
    step()  # warm-up
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds or n < 2:
        step()
        n += 1
    return n / (time.perf_counter() - start)


def latencies(seconds: float, step) -> list:
    step()
    out, start = [], time.perf_counter()
    while time.perf_counter() - start < seconds or len(out) < 5:
        t = time.perf_counter()
        step()
        out.append(time.perf_counter() - t)
    return sorted(out)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--arch", default="paper")
    p.add_argument("--size", type=int, default=224)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    a = p.parse_args()
    if a.device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("pytorch_model.py: --device cuda, but torch sees no CUDA device; use --device cpu")
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    dev = torch.device(a.device)
    net = SelfNet(a.arch).to(dev)
    x1, p1 = torch.randn(1, 3, a.size, a.size, device=dev), torch.randn(1, 51, device=dev)
    x64, p64 = torch.randn(64, 3, a.size, a.size, device=dev), torch.randn(64, 51, device=dev)
    y64 = torch.randint(0, 2, (64,), device=dev)
    net.eval()
    with torch.no_grad():
        lat = latencies(a.seconds, synchronised(lambda: net(x1, p1), a.device))
        throughput = 64 * rate(a.seconds, synchronised(lambda: net(x64, p64), a.device))
    net.train()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    loss_fn = nn.CrossEntropyLoss()

    def train_step():
        opt.zero_grad()
        loss_fn(net(x64, p64), y64).backward()
        opt.step()

    train = 64 * rate(a.seconds, synchronised(train_step, a.device))
    print(json.dumps({
        "device": a.device if a.device == "cpu" else torch.cuda.get_device_name(0),
        "threads": a.threads,
        "latency_p50_ms": 1000 * lat[len(lat) // 2],
        "inference_samples_per_sec": throughput,
        "train_samples_per_sec": train,
        "torch": torch.__version__,
    }))


if __name__ == "__main__":
    main()
