"""Grounded SAM 2 weights with random values, saved where a user's downloaded weights go:
``python -m tests.segmenter.random_weights OUT`` writes OUT/grounding-dino-tiny/ and
OUT/sam2.1_hiera_tiny.pt. The real model classes are built from configs on the CPU (nothing
is downloaded). Grounding DINO is shrunk (a 1-layer BERT, a small Swin) so that a frame
takes about a second on two cores; SAM 2 is its smallest published config (hiera tiny).

It runs as its own process: torch's triton, imported in a process that rendered with
MuJoCo's EGL (Mesa's LLVM), crashes it, so no test process imports torch.
"""

from __future__ import annotations

import sys
from pathlib import Path

SAM2_TINY = "configs/sam2.1/sam2.1_hiera_t.yaml"
GDINO_DIR, SAM2_FILE = "grounding-dino-tiny", "sam2.1_hiera_tiny.pt"
VOCAB = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", "the", "a", "small", "large",
         "red", "green", "blue", "yellow", "mug", "box", "can", "object"]  # fmt: skip


def save_random_grounding_dino(out: Path) -> None:
    """A small Grounding DINO with random weights, saved as `transformers` saves a model."""
    import torch
    from transformers import (
        BertConfig,
        BertTokenizerFast,
        GroundingDinoConfig,
        GroundingDinoForObjectDetection,
        GroundingDinoImageProcessor,
        GroundingDinoProcessor,
        SwinConfig,
    )

    torch.manual_seed(0)
    out.mkdir(parents=True)
    vocab = out / "vocab.txt"
    vocab.write_text("\n".join(VOCAB) + "\n")
    config = GroundingDinoConfig(
        backbone_config=SwinConfig(embed_dim=24, depths=[1, 1, 1, 1], num_heads=[1, 1, 2, 2],
                                   window_size=7, out_indices=[2, 3, 4]),
        text_config=BertConfig(vocab_size=len(VOCAB), hidden_size=32, num_hidden_layers=1,
                               num_attention_heads=2, intermediate_size=64),
        d_model=32, encoder_layers=1, decoder_layers=2, encoder_ffn_dim=64, decoder_ffn_dim=64,
        encoder_attention_heads=2, decoder_attention_heads=2, num_queries=30,
    )  # fmt: skip
    GroundingDinoForObjectDetection(config).save_pretrained(out)
    GroundingDinoProcessor(
        image_processor=GroundingDinoImageProcessor(
            size={"shortest_edge": 240, "longest_edge": 320}
        ),
        tokenizer=BertTokenizerFast(str(vocab)),
    ).save_pretrained(out)


def save_random_sam2(path: Path, config: str = SAM2_TINY) -> None:
    """SAM 2 built from `config` with random weights, saved as Meta's checkpoints are."""
    import torch
    from sam2.build_sam import build_sam2

    torch.manual_seed(0)
    model = build_sam2(config, ckpt_path=None, device="cpu")
    torch.save({"model": model.state_dict()}, path)


if __name__ == "__main__":
    out = Path(sys.argv[1])
    save_random_grounding_dino(out / GDINO_DIR)
    save_random_sam2(out / SAM2_FILE)
