"""Chimera's models in plain PyTorch eager (the reference `chimera bench --reference` runs).

The same architectures, sizes and parameter names as the C++ models in models/ (so parameter
counts match exactly and a C++ state dict would load): ViT-S/14 in the DINOv2 layout, the
observation encoder, the Kinaema memory with its shared GRU gate, the LBHT / History
Transformer, the pose decoder and the MIM head; attention through
torch.nn.functional.scaled_dot_product_attention. Written the way a PyTorch user would write
them: no fusion, no CUDA graphs; for training bf16 via torch.autocast by the caller (fp32
masters), for inference the weights themselves in bf16 (prepare_for_inference). Activation
checkpointing follows train.activation_checkpointing as the C++ models apply it, through
torch.utils.checkpoint (non-reentrant): `encoder` recomputes every ViT in chunks of
train.recompute_chunk images, `full` also each teacher block and each student update; so both
sides of a comparison store and recompute the same things.

Sizes come from a resolved Chimera config (the YAML `chimera config print` writes), read with
pyyaml: ModelSizes.from_config(yaml.safe_load(...)).
"""
import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.checkpoint import checkpoint


@dataclass
class ModelSizes:
    image_size: int = 112
    # encoder (ViT-S/14)
    embed_dim: int = 384
    depth: int = 12
    heads: int = 6
    mlp_ratio: float = 4.0
    patch_size: int = 14
    pos_grid: int = 37
    layerscale_init: float = 1.0
    patch_proj_dim: int = 64
    odom_dim: int = 64
    # student (Kinaema)
    slots: int = 20
    student_dim: int = 3072
    student_layers: int = 3
    student_heads: int = 24
    student_mlp_ratio: float = 4.0
    gru_layers: int = 3
    # teacher (LBHT)
    bottleneck: bool = True
    tokens: int = 20
    teacher_dim: int = 3072
    teacher_layers: int = 7
    teacher_heads: int = 24
    teacher_mlp_ratio: float = 4.0
    causal: bool = False
    # decoder
    decoder_dim: int = 384
    decoder_blocks: int = 4
    decoder_heads: int = 6
    decoder_mlp_ratio: float = 4.0
    head_hidden: int = 384
    mim_blocks: int = 2
    mim_mask_ratio: float = 0.75
    # train.activation_checkpointing (default full, as in C++) and train.recompute_chunk
    recompute_encoder: bool = True
    recompute_sequence: bool = True
    recompute_chunk: int = 256

    @staticmethod
    def from_config(cfg):
        """cfg: the resolved config as a dict (every key present, as `chimera config print` writes)."""
        m = cfg.get("model", {})
        e, s, t, d = m.get("encoder", {}), m.get("student", {}), m.get("teacher", {}), m.get("decoder", {})
        o = ModelSizes()
        o.image_size = int(cfg.get("data", {}).get("image_size", o.image_size))
        for key in ("embed_dim", "depth", "heads", "mlp_ratio", "patch_size", "pos_grid", "layerscale_init",
                    "patch_proj_dim", "odom_dim"):
            if key in e:
                setattr(o, key, type(getattr(o, key))(e[key]))
        for key, attr in (("slots", "slots"), ("dim", "student_dim"), ("layers", "student_layers"),
                          ("heads", "student_heads"), ("mlp_ratio", "student_mlp_ratio"), ("gru_layers", "gru_layers")):
            if key in s:
                setattr(o, attr, type(getattr(o, attr))(s[key]))
        for key, attr in (("bottleneck", "bottleneck"), ("tokens", "tokens"), ("dim", "teacher_dim"),
                          ("layers", "teacher_layers"), ("heads", "teacher_heads"),
                          ("mlp_ratio", "teacher_mlp_ratio"), ("causal", "causal")):
            if key in t:
                setattr(o, attr, type(getattr(o, attr))(t[key]))
        for key, attr in (("dim", "decoder_dim"), ("blocks", "decoder_blocks"), ("heads", "decoder_heads"),
                          ("mlp_ratio", "decoder_mlp_ratio"), ("head_hidden", "head_hidden"),
                          ("mim_blocks", "mim_blocks"), ("mim_mask_ratio", "mim_mask_ratio")):
            if key in d:
                setattr(o, attr, type(getattr(o, attr))(d[key]))
        train = cfg.get("train", {})
        mode = train.get("activation_checkpointing", "full")
        o.recompute_encoder, o.recompute_sequence = mode in ("encoder", "full"), mode == "full"
        o.recompute_chunk = int(train.get("recompute_chunk", o.recompute_chunk))
        return o

    @property
    def num_patches(self):
        return (self.image_size // self.patch_size) ** 2

    @property
    def obs_dim(self):
        return self.num_patches * self.patch_proj_dim + self.odom_dim


def recomputed(fn, *args):
    """fn(*args), recomputed in backward when gradients are recorded (else just run)."""
    return checkpoint(fn, *args, use_reentrant=False) if torch.is_grad_enabled() else fn(*args)


def layer_norm(dim):
    return nn.LayerNorm(dim, eps=1e-6)


class Mlp(nn.Module):
    def __init__(self, d_in, hidden, d_out):
        super().__init__()
        self.fc1 = nn.Linear(d_in, hidden)
        self.fc2 = nn.Linear(hidden, d_out)

    def forward(self, x):
        return self.fc2(F.gelu(self.fc1(x)))


class LayerScale(nn.Module):
    def __init__(self, dim, init):
        super().__init__()
        self.gamma = nn.Parameter(torch.full((dim,), float(init)))

    def forward(self, x):
        return x * self.gamma


class SelfAttention(nn.Module):
    def __init__(self, dim, heads):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x, mask=None, causal=False):
        n, l, d = x.shape
        qkv = self.qkv(x).view(n, l, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2], attn_mask=mask, is_causal=causal)
        return self.proj(out.transpose(1, 2).reshape(n, l, d))


class CrossAttention(nn.Module):
    def __init__(self, dim, kv_dim, heads):
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(kv_dim, 2 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x, memory, key_valid=None):
        n, lq, d = x.shape
        lk, h = memory.shape[1], self.heads
        q = self.q(x).view(n, lq, h, d // h).transpose(1, 2)
        kv = self.kv(memory).view(n, lk, 2, h, d // h).permute(2, 0, 3, 1, 4)
        mask = None if key_valid is None else key_valid.view(n, 1, 1, lk)
        out = F.scaled_dot_product_attention(q, kv[0], kv[1], attn_mask=mask)
        return self.proj(out.transpose(1, 2).reshape(n, lq, d))


class TransformerBlock(nn.Module):
    def __init__(self, dim, heads, mlp_ratio, layerscale_init=0.0):
        super().__init__()
        self.norm1 = layer_norm(dim)
        self.attn = SelfAttention(dim, heads)
        self.ls1 = LayerScale(dim, layerscale_init) if layerscale_init > 0 else None
        self.norm2 = layer_norm(dim)
        self.mlp = Mlp(dim, int(dim * mlp_ratio), dim)
        self.ls2 = LayerScale(dim, layerscale_init) if layerscale_init > 0 else None

    def forward(self, x, mask=None, causal=False):
        a = self.attn(self.norm1(x), mask, causal)
        y = x + (self.ls1(a) if self.ls1 is not None else a)
        m = self.mlp(self.norm2(y))
        return y + (self.ls2(m) if self.ls2 is not None else m)


class PatchEmbed(nn.Module):
    def __init__(self, dim, patch):
        super().__init__()
        self.proj = nn.Conv2d(3, dim, patch, stride=patch)


class ViT(nn.Module):
    def __init__(self, o: ModelSizes, mask_token=False):
        super().__init__()
        d = o.embed_dim
        self.o = o
        self.cls_token = nn.Parameter(torch.zeros(1, 1, d))
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + o.pos_grid ** 2, d))
        self.mask_token = nn.Parameter(torch.zeros(1, d)) if mask_token else None
        self.patch_embed = PatchEmbed(d, o.patch_size)
        self.blocks = nn.ModuleList(TransformerBlock(d, o.heads, o.mlp_ratio, o.layerscale_init) for _ in range(o.depth))
        self.norm = layer_norm(d)

    def resized_pos_embed(self, gh, gw):
        g, d = self.o.pos_grid, self.o.embed_dim
        if gh == g and gw == g:
            return self.pos_embed
        cached = getattr(self, "frozen_pos_embed", None)
        if cached is not None and (gh, gw) in cached:
            return cached[(gh, gw)]
        cls_pos, grid = self.pos_embed[:, :1], self.pos_embed[:, 1:].reshape(1, g, g, d).permute(0, 3, 1, 2)
        grid = F.interpolate(grid.float(), scale_factor=((gh + 0.1) / g, (gw + 0.1) / g), mode="bicubic",
                             align_corners=False, recompute_scale_factor=False)
        grid = grid.to(self.pos_embed.dtype).permute(0, 2, 3, 1).reshape(1, gh * gw, d)
        resized = torch.cat([cls_pos, grid], 1)
        if cached is not None:
            cached[(gh, gw)] = resized.detach()
        return resized

    def forward(self, images, mask=None):
        if not (self.o.recompute_encoder and torch.is_grad_enabled()):
            return self.features(images, mask)
        chunk = self.o.recompute_chunk
        masks = mask.split(chunk) if mask is not None else [None] * len(images.split(chunk))
        return torch.cat([recomputed(self.features, x, m) for x, m in zip(images.split(chunk), masks)])

    def features(self, images, mask=None):
        n, p = images.shape[0], self.o.patch_size
        gh, gw = images.shape[2] // p, images.shape[3] // p
        x = self.patch_embed.proj(images).flatten(2).transpose(1, 2)
        if mask is not None:
            x = torch.where(mask.unsqueeze(-1), self.mask_token.to(x.dtype).unsqueeze(0), x)
        x = torch.cat([self.cls_token.expand(n, -1, -1).to(x.dtype), x], 1)
        x = x + self.resized_pos_embed(gh, gw).to(x.dtype)
        for block in self.blocks:
            x = block(x)
        return self.norm(x)[:, 1:]


class ObservationEncoder(nn.Module):
    def __init__(self, o: ModelSizes):
        super().__init__()
        self.vit = ViT(o)
        self.patch_proj = nn.Linear(o.embed_dim, o.patch_proj_dim)
        self.odom_mlp = Mlp(7, o.odom_dim, o.odom_dim)

    def forward(self, images, odometry):
        x = self.patch_proj(self.vit(images)).flatten(1)
        return torch.cat([x, self.odom_mlp(odometry.to(x.dtype))], 1)

    def encode_sequence(self, images, odometry):
        b, t = images.shape[:2]
        return self.forward(images.flatten(0, 1), odometry.flatten(0, 1)).view(b, t, -1)


class GruGate(nn.Module):
    def __init__(self, dim, layers):
        super().__init__()
        self.cells = nn.ModuleList(nn.GRUCell(dim, dim) for _ in range(layers))

    def forward(self, x, hidden):
        for cell in self.cells:
            x = cell(x, hidden)
        return x


class Kinaema(nn.Module):
    def __init__(self, o: ModelSizes):
        super().__init__()
        s, e = o.slots, o.student_dim
        self.slots, self.dim, self.obs_dim = s, e, o.obs_dim
        self.memory0 = nn.Parameter(torch.randn(s, e) * 0.02)
        self.slot_embed = nn.Parameter(torch.randn(s, e) * 0.02)
        self.correction = nn.Linear(e + o.obs_dim, e)
        self.blocks = nn.ModuleList(TransformerBlock(e, o.student_heads, o.student_mlp_ratio)
                                    for _ in range(o.student_layers))
        self.norm = layer_norm(e)
        self.gate = GruGate(e, o.gru_layers)

    def init_memory(self, batch):
        return self.memory0.unsqueeze(0).expand(batch, -1, -1)

    def forward(self, memory, obs_token):
        b, s, e = memory.shape
        w = self.correction.weight
        x = F.linear(memory + self.slot_embed, w[:, :e]) + F.linear(obs_token, w[:, e:], self.correction.bias).unsqueeze(1)
        for block in self.blocks:
            x = block(x)
        x = self.norm(x)
        return self.gate(x.reshape(b * s, e), memory.reshape(b * s, e)).view(b, s, e)


def sinusoidal(steps, dim, base=10000.0):
    half = dim // 2
    freqs = torch.exp(torch.arange(half, device=steps.device, dtype=torch.float32) * (-math.log(base) * 2.0 / dim))
    angles = steps.float().unsqueeze(-1) * freqs
    return torch.cat([torch.sin(angles), torch.cos(angles)], -1)


class HistoryTransformer(nn.Module):
    def __init__(self, o: ModelSizes):
        super().__init__()
        self.o = o
        self.input_proj = nn.Linear(o.obs_dim, o.teacher_dim)
        self.bottleneck_tokens = nn.Parameter(torch.randn(o.tokens, o.teacher_dim) * 0.02) if o.bottleneck else None
        self.blocks = nn.ModuleList(TransformerBlock(o.teacher_dim, o.teacher_heads, o.teacher_mlp_ratio)
                                    for _ in range(o.teacher_layers))
        self.norm = layer_norm(o.teacher_dim)

    def forward(self, obs):
        """obs (B, T, obs_dim), every frame observed -> memory tokens (B, S, E) (LBHT) or (B, T, E)."""
        b, t, _ = obs.shape
        steps = torch.arange(1, t + 1, device=obs.device)
        x = self.input_proj(obs) + sinusoidal(steps, self.o.teacher_dim).to(obs.dtype)
        s = self.o.tokens if self.o.bottleneck else 0
        if s:
            x = torch.cat([x, self.bottleneck_tokens.unsqueeze(0).expand(b, -1, -1).to(x.dtype)], 1)
        mask, causal = None, False
        if self.o.causal:
            if s == 0:
                causal = True
            else:
                mask = torch.ones(t + s, t + s, dtype=torch.bool, device=obs.device)
                mask[:t, :t] = torch.ones(t, t, dtype=torch.bool, device=obs.device).tril()
                mask[:t, t:] = False
        for block in self.blocks:
            x = recomputed(block, x, mask, causal) if self.o.recompute_sequence else block(x, mask, causal)
        x = self.norm(x)
        return x[:, t:] if s else x[:, :t]


def reshape_memory(memory, dim):
    b, s, e = memory.shape
    return memory.reshape(b, s * (e // dim), dim)


class PoseDecoder(nn.Module):
    def __init__(self, o: ModelSizes, memory_dim, mask_token=False):
        super().__init__()
        d = o.decoder_dim
        self.dim = d
        self.goal_encoder = ViT(o, mask_token=mask_token)
        self.norm_query = layer_norm(d)
        self.norm_memory = layer_norm(d)
        self.cross_attn = CrossAttention(d, d, o.decoder_heads)
        self.cls_token = nn.Parameter(torch.randn(1, 1, d) * 0.02)
        self.blocks = nn.ModuleList(TransformerBlock(d, o.decoder_heads, o.decoder_mlp_ratio)
                                    for _ in range(o.decoder_blocks))
        self.norm = layer_norm(d)
        self.head = Mlp(d, o.head_hidden, 12)

    def encode_goals(self, goal_images):
        b, q = goal_images.shape[:2]
        tokens = self.goal_encoder(goal_images.flatten(0, 1))
        return tokens.view(b, q, tokens.shape[1], tokens.shape[2])

    def decode_tokens(self, memory, goal_tokens):
        b, q, p, d = goal_tokens.shape
        mem = reshape_memory(memory, d)
        x = self.cross_attn(self.norm_query(goal_tokens.reshape(b, q * p, d)), self.norm_memory(mem))
        x = x.view(b * q, p, d)
        x = torch.cat([self.cls_token.expand(b * q, 1, d).to(x.dtype), x], 1)
        for block in self.blocks:
            x = block(x)
        return self.head(self.norm(x[:, 0])).view(b, q, 12)

    def forward(self, memory, goal_images):
        return self.decode_tokens(memory, self.encode_goals(goal_images))


class MimHead(nn.Module):
    def __init__(self, o: ModelSizes, memory_dim):
        super().__init__()
        d = o.decoder_dim
        self.norm_query = layer_norm(d)
        self.norm_memory = layer_norm(d)
        self.cross_attn = CrossAttention(d, d, o.decoder_heads)
        self.blocks = nn.ModuleList(TransformerBlock(d, o.decoder_heads, o.decoder_mlp_ratio)
                                    for _ in range(o.mim_blocks))
        self.norm = layer_norm(d)
        self.pred = nn.Linear(d, o.patch_size * o.patch_size * 3)

    def forward(self, memory, goal_tokens):
        b, q, p, d = goal_tokens.shape
        mem = reshape_memory(memory, d)
        x = goal_tokens.reshape(b, q * p, d)
        x = x + self.cross_attn(self.norm_query(x), self.norm_memory(mem))
        x = x.view(b * q, p, d)
        for block in self.blocks:
            x = block(x)
        return self.pred(self.norm(x)).view(b, q, p, -1)


class StudentModel(nn.Module):
    def __init__(self, o: ModelSizes):
        super().__init__()
        self.o = o
        self.obs_encoder = ObservationEncoder(o)
        self.memory = Kinaema(o)
        self.decoder = PoseDecoder(o, o.student_dim)

    def encode_frames(self, images, odometry):
        return self.obs_encoder.encode_sequence(images, odometry)

    def init_memory(self, batch):
        return self.memory.init_memory(batch)

    def update(self, memory, obs_token):
        if self.o.recompute_sequence:
            return recomputed(self.memory, memory, obs_token)
        return self.memory(memory, obs_token)

    def decode(self, memory, goal_images):
        return self.decoder(memory, goal_images)


class TeacherModel(nn.Module):
    def __init__(self, o: ModelSizes):
        super().__init__()
        self.o = o
        self.obs_encoder = ObservationEncoder(o)
        self.transformer = HistoryTransformer(o)
        self.decoder = PoseDecoder(o, o.teacher_dim, mask_token=True)
        self.mim_head = MimHead(o, o.teacher_dim)

    def encode_frames(self, images, odometry):
        return self.obs_encoder.encode_sequence(images, odometry)

    def memory(self, obs):
        return self.transformer(obs)

    def decode(self, memory, goal_images):
        return self.decoder(memory, goal_images)

    def mim(self, memory, goal_images, mask):
        b, q = goal_images.shape[:2]
        tokens = self.decoder.goal_encoder(goal_images.flatten(0, 1), mask.flatten(0, 1))
        return self.mim_head(memory, tokens.view(b, q, tokens.shape[1], tokens.shape[2]))

    def mim_mask(self, goal_images):
        b, q = goal_images.shape[:2]
        p = self.o.patch_size
        patches = (goal_images.shape[3] // p) * (goal_images.shape[4] // p)
        masked = min(max(round(self.o.mim_mask_ratio * patches), 1), patches - 1)
        noise = torch.rand(b * q, patches, device=goal_images.device)
        return (noise.argsort(1).argsort(1) < masked).view(b, q, patches)


@torch.no_grad()
def prepare_for_inference(model, dtype):
    """What a user serving the model does once: eval mode, weights in `dtype` (no autocast
    casts per call), each LayerScale folded into the Linear before it, and each ViT's position
    embedding resized once per grid instead of on every call."""
    for block in model.modules():
        if isinstance(block, TransformerBlock):
            for scale, linear in ((block.ls1, block.attn.proj), (block.ls2, block.mlp.fc2)):
                if scale is not None:
                    linear.weight.mul_(scale.gamma[:, None])
                    linear.bias.mul_(scale.gamma)
            block.ls1 = block.ls2 = None
    model.to(dtype).eval()
    for vit in model.modules():
        if isinstance(vit, ViT):
            vit.frozen_pos_embed = {}
    return model


# ---- losses (models/losses.h) ------------------------------------------------------------

def rpe_loss(pred, target, valid):
    per_query = (pred - target).abs().sum(-1)
    v = valid.to(per_query.dtype)
    return (per_query * v).sum() / v.sum().clamp_min(1.0)


def distillation_loss(memory, target):
    return (memory - target).abs().flatten(1).sum(1).mean()


def patchify(images, p):
    *lead, c, h, w = images.shape
    x = images.reshape(*lead, c, h // p, p, w // p, p)
    n = len(lead)
    x = x.permute(*range(n), n + 1, n + 3, n + 2, n + 4, n)  # (..., gh, gw, py, px, c)
    return x.reshape(*lead, (h // p) * (w // p), p * p * c)


def mim_loss(pred, images, mask, p, eps=1e-6):
    t = patchify(images, p)
    t = (t - t.mean(-1, keepdim=True)) / torch.sqrt(t.var(-1, unbiased=False, keepdim=True) + eps)
    per_patch = ((pred - t) ** 2).mean(-1)
    m = mask.to(per_patch.dtype)
    return (per_patch * m).sum() / m.sum().clamp_min(1.0)


def count_parameters(module):
    return sum(p.numel() for p in module.parameters())
