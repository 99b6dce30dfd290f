"""Checks a selfsense checkpoint against torchvision's resnet18.

Usage: torchvision_check.py CHECKPOINT.safetensors IO.safetensors

The checkpoint's backbone must load into torchvision.models.resnet18
(num_classes=19) under torchvision's own parameter names, and the backbone
features, the paper head's logits, the vanilla gradient and the guided
backpropagation (FlashTorch's way: backward hooks on every ReLU clamping the
gradient at zero) must agree with the outputs selfsense wrote.
"""

import sys

import torch
import torch.nn as nn
import torchvision
from safetensors.torch import load_file

HEAD = ("fc0.", "fc1.", "fc2.")


def main() -> None:
    weights = load_file(sys.argv[1])
    io = load_file(sys.argv[2])
    backbone = {k: v for k, v in weights.items() if not k.startswith(HEAD)}
    net = torchvision.models.resnet18(num_classes=19)
    missing, unexpected = net.load_state_dict(backbone, strict=False)
    assert not unexpected, f"names torchvision does not know: {unexpected}"
    assert all(k.endswith("num_batches_tracked") for k in missing), f"missing: {missing}"
    net.eval()

    fc0 = nn.Linear(51, 76)
    fc1 = nn.Linear(95, 32)
    fc2 = nn.Linear(32, 2)
    for name, layer in (("fc0", fc0), ("fc1", fc1), ("fc2", fc2)):
        layer.load_state_dict({"weight": weights[f"{name}.weight"], "bias": weights[f"{name}.bias"]})
    relu0, relu1 = nn.ReLU(), nn.ReLU()

    def forward(images, proprio):
        seen = net(images)
        felt = relu0(fc0(proprio))
        return fc2(relu1(fc1(torch.cat([seen, felt], 1))))

    images, proprio = io["images"], io["proprio"]
    with torch.no_grad():
        features = net(images)
        logits = forward(images, proprio)
    close = lambda a, b, tol: torch.allclose(a, b, atol=tol, rtol=tol)
    assert close(features, io["features"], 1e-4), (features - io["features"]).abs().max()
    assert close(logits, io["logits"], 1e-4), (logits - io["logits"]).abs().max()

    def gradient(guided: bool):
        hooks = []
        if guided:
            for module in list(net.modules()) + [relu0, relu1]:
                if isinstance(module, nn.ReLU):
                    module.inplace = False
                    hooks.append(module.register_full_backward_hook(
                        lambda m, grad_in, grad_out: (torch.clamp(grad_in[0], min=0.0),)))
        x = images[:1].clone().requires_grad_(True)
        forward(x, proprio[:1])[0, 1].backward()
        for h in hooks:
            h.remove()
        return x.grad

    vanilla = gradient(False)
    guided = gradient(True)
    scale = lambda t: t.abs().max().item()
    assert close(vanilla / scale(vanilla), io["vanilla"] / scale(vanilla), 1e-4), "vanilla gradients differ"
    assert close(guided / scale(guided), io["guided"] / scale(guided), 1e-4), "guided backpropagation differs"
    assert not close(vanilla, guided, 1e-6), "guided equals vanilla: the hooks did nothing"
    print(f"torchvision agrees: {len(backbone)} backbone tensors, features, logits, vanilla and guided gradients")


if __name__ == "__main__":
    main()
