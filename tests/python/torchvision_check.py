"""Checks a selfsense checkpoint against torchvision's resnet18.

Usage: torchvision_check.py CHECKPOINT.safetensors IO.safetensors

The checkpoint's backbone must load into torchvision.models.resnet18
(num_classes=19) under torchvision's own parameter names, and the backbone
features, the paper head's logits, the vanilla gradient and the guided
backpropagation must agree with the outputs selfsense wrote. Guided
backpropagation is FlashTorch's: hooks on the backbone's nn.ReLU modules
only, each passing back the positive part of the gradient arriving times
the module's output; the head's rectifiers are functional (F.relu, as in
the authors' code), so no hook sees them. Hooking them too must give a
different gradient, so the check tells where the rule applies.
"""

import sys

import torch
import torch.nn as nn
import torch.nn.functional as F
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
    # The head's rectifiers: functional in the authors' code. As modules
    # here only so that the check can hook them and see the difference.
    head_relus = [nn.ReLU(), nn.ReLU()]
    hooked_head = False

    def head_relu(i, x):
        return head_relus[i](x) if hooked_head else F.relu(x)

    def forward(images, proprio):
        seen = net(images)
        felt = head_relu(0, fc0(proprio))
        return fc2(head_relu(1, fc1(torch.cat([seen, felt], 1))))

    images, proprio = io["images"], io["proprio"]
    with torch.no_grad():
        features = net(images)
        logits = forward(images, proprio)
    close = lambda a, b, tol: torch.allclose(a, b, atol=tol, rtol=tol)
    assert close(features, io["features"], 1e-4), (features - io["features"]).abs().max()
    assert close(logits, io["logits"], 1e-4), (logits - io["logits"]).abs().max()

    def gradient(modules):
        # Each module's outputs of the forward pass, last first: a module
        # torchvision calls twice per block (BasicBlock.relu) is run backward
        # in the opposite order.
        outputs = {}

        def keep(module, inputs, output):
            outputs.setdefault(module, []).append(output.detach())

        def rule(module, grad_input, grad_output):
            return (grad_output[0].clamp(min=0.0) * outputs[module].pop(),)

        hooks = []
        for module in modules:
            module.inplace = False
            hooks.append(module.register_forward_hook(keep))
            hooks.append(module.register_full_backward_hook(rule))
        x = images[:1].clone().requires_grad_(True)
        forward(x, proprio[:1])[0, 1].backward()
        for h in hooks:
            h.remove()
        return x.grad

    backbone_relus = [m for m in net.modules() if isinstance(m, nn.ReLU)]
    vanilla = gradient([])
    guided = gradient(backbone_relus)
    hooked_head = True
    everywhere = gradient(backbone_relus + head_relus)
    hooked_head = False
    scale = lambda t: t.abs().max().item()
    assert close(vanilla / scale(vanilla), io["vanilla"] / scale(vanilla), 1e-4), "vanilla gradients differ"
    assert close(guided / scale(guided), io["guided"] / scale(guided), 1e-4), "guided backpropagation differs"
    assert not close(vanilla, guided, 1e-6), "guided equals vanilla: the hooks did nothing"
    assert not close(everywhere / scale(everywhere), io["guided"] / scale(everywhere), 1e-3), \
        "the rule at the head's rectifiers too gives the same gradient: this input cannot tell where it applies"
    print(f"torchvision agrees: {len(backbone)} backbone tensors, features, logits, vanilla and guided gradients")


if __name__ == "__main__":
    main()
