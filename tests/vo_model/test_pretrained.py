import pytest
import torch
import torch.nn.functional as F
from safetensors.torch import save_file

from tests.vo_model.helpers import micro_config
from vo_model import VOT, load_pretrained

D, HEADS, BLOCKS, P = 32, 2, 2, 4


def fake_timm(depth_adapter: bool = False, prefix: str = "blocks") -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)

    def r(*s):
        return torch.randn(*s, generator=g) * 0.2

    sd = {"cls_token": r(1, 1, D), "pos_embed": r(1, 17, D), "norm.weight": 1 + r(D),
          "norm.bias": r(D), "head.weight": r(10, D), "head.bias": r(10)}
    if depth_adapter:
        sd["input_adapters.rgb.proj.weight"] = r(D, 3, P, P)
        sd["input_adapters.rgb.proj.bias"] = r(D)
        sd["input_adapters.depth.proj.weight"] = r(D, 1, P, P)
        sd["input_adapters.depth.proj.bias"] = r(D)
    else:
        sd["patch_embed.proj.weight"] = r(D, 3, P, P)
        sd["patch_embed.proj.bias"] = r(D)
    for i in range(BLOCKS):
        b = f"{prefix}.{i}."
        sd.update({b + "norm1.weight": 1 + r(D), b + "norm1.bias": r(D),
                   b + "attn.qkv.weight": r(3 * D, D), b + "attn.qkv.bias": r(3 * D),
                   b + "attn.proj.weight": r(D, D), b + "attn.proj.bias": r(D),
                   b + "norm2.weight": 1 + r(D), b + "norm2.bias": r(D),
                   b + "mlp.fc1.weight": r(4 * D, D), b + "mlp.fc1.bias": r(4 * D),
                   b + "mlp.fc2.weight": r(D, 4 * D), b + "mlp.fc2.bias": r(D)})
    return sd


def timm_block(x, sd, i):
    """The timm ViT block, written out: x + attn(norm1(x)), then x + mlp(norm2(x))."""
    b = f"blocks.{i}."
    h = F.layer_norm(x, (D,), sd[b + "norm1.weight"], sd[b + "norm1.bias"], eps=1e-6)
    bsz, n, _ = h.shape
    qkv = F.linear(h, sd[b + "attn.qkv.weight"], sd[b + "attn.qkv.bias"])
    q, k, v = qkv.reshape(bsz, n, 3, HEADS, D // HEADS).permute(2, 0, 3, 1, 4)
    a = torch.softmax(q @ k.transpose(-2, -1) / (D // HEADS) ** 0.5, -1) @ v
    x = x + F.linear(a.transpose(1, 2).reshape(bsz, n, D), sd[b + "attn.proj.weight"], sd[b + "attn.proj.bias"])
    h = F.layer_norm(x, (D,), sd[b + "norm2.weight"], sd[b + "norm2.bias"], eps=1e-6)
    h = F.linear(F.gelu(F.linear(h, sd[b + "mlp.fc1.weight"], sd[b + "mlp.fc1.bias"])),
                 sd[b + "mlp.fc2.weight"], sd[b + "mlp.fc2.bias"])
    return x + h


def test_timm_vit_mapping_is_functionally_exact(tmp_path):
    sd = fake_timm()
    save_file(sd, tmp_path / "vit.safetensors")
    cfg = micro_config(dim=D, heads=HEADS, depth=BLOCKS, tokenizer="linear", patch_size=P,
                       layout="height", modalities=("rgb", "depth"))
    m = VOT(cfg).eval()
    rep = load_pretrained(m, tmp_path / "vit.safetensors", strict=True)
    assert "encoder.layers.1.self_attn.in_proj_weight" in rep["loaded"]
    assert torch.equal(m.tokenizers["rgb"].proj.weight, sd["patch_embed.proj.weight"])
    assert torch.allclose(m.tokenizers["depth"].proj.weight, sd["patch_embed.proj.weight"].sum(1, keepdim=True))
    assert any(s.startswith("head.weight") for s in rep["skipped"])
    x = torch.randn(2, 7, D)
    ref = x
    for i in range(BLOCKS):
        ref = timm_block(ref, sd, i)
    ref = F.layer_norm(ref, (D,), sd["norm.weight"], sd["norm.bias"], eps=1e-6)
    with torch.no_grad():
        out = m.encoder(x)
    assert torch.allclose(out, ref, atol=1e-5)


def test_multimae_naming_and_torch_file(tmp_path):
    sd = fake_timm(depth_adapter=True, prefix="encoder")
    torch.save({"model": sd}, tmp_path / "mm.pth")
    cfg = micro_config(dim=D, heads=HEADS, depth=1, tokenizer="linear", patch_size=P,
                       layout="channels", modalities=("rgb", "depth"))
    m = VOT(cfg)
    rep = load_pretrained(m, tmp_path / "mm.pth")
    w = sd["input_adapters.depth.proj.weight"]
    assert torch.allclose(m.tokenizers["depth"].proj.weight, torch.cat([w, w], 1) * 0.5)
    assert torch.equal(m.encoder.layers[0].linear1.weight, sd["encoder.0.mlp.fc1.weight"])
    assert any("model has 1 blocks" in s for s in rep["skipped"])


def test_wrong_width_fails(tmp_path):
    save_file(fake_timm(), tmp_path / "vit.safetensors")
    m = VOT(micro_config(dim=64, heads=2, depth=1))
    with pytest.raises(ValueError, match="do not fit"):
        load_pretrained(m, tmp_path / "vit.safetensors")
    with pytest.raises(ValueError, match="no such file"):
        load_pretrained(m, tmp_path / "none.safetensors")
