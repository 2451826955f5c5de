"""Write a tiny SmolVLM (config, byte-level tokenizer, processor) into a folder, for SmolVLA's
`--policy.vlm_model_name` with `--policy.load_vlm_weights=false`: LeRobot's VLA then trains on
CPU from random weights, and nothing is downloaded. Run with the LeRobot environment's Python:

    python tests/lerobot_tiny_smolvlm.py OUT_DIR
"""

import sys
from pathlib import Path

from tokenizers import Tokenizer, models, pre_tokenizers
from transformers import PreTrainedTokenizerFast, SmolVLMConfig, SmolVLMImageProcessor, SmolVLMProcessor, SmolVLMVideoProcessor

out = Path(sys.argv[1])
# SmolVLA reads fake_image_token_id and global_image_token_id off the tokenizer
special = {"fake_image_token": "<fake_token_around_image>", "image_token": "<image>",
           "global_image_token": "<global-img>", "end_of_utterance_token": "<end_of_utterance>"}
vocab = {"<unk>": 0, "<pad>": 1, "<s>": 2, "</s>": 3}
for c in [chr(i) for i in range(32, 127)] + ["\n"]:
    vocab.setdefault(c, len(vocab))
backend = Tokenizer(models.WordLevel(vocab, unk_token="<unk>"))
backend.pre_tokenizer = pre_tokenizers.Split("", "isolated")  # one token per character
tokenizer = PreTrainedTokenizerFast(tokenizer_object=backend, unk_token="<unk>", pad_token="<pad>", bos_token="<s>",
                                    eos_token="</s>", extra_special_tokens=special)
tokenizer.add_special_tokens({"additional_special_tokens": list(special.values())})
config = SmolVLMConfig(
    vision_config={"hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 1, "num_attention_heads": 2,
                   "image_size": 64, "patch_size": 16},
    text_config={"hidden_size": 64, "intermediate_size": 128, "num_hidden_layers": 2, "num_attention_heads": 4,
                 "num_key_value_heads": 2, "head_dim": 16, "vocab_size": len(tokenizer), "max_position_embeddings": 512},
    scale_factor=2, image_token_id=tokenizer.convert_tokens_to_ids("<image>"))
config.save_pretrained(out)
images = SmolVLMImageProcessor(size={"longest_edge": 64}, max_image_size={"longest_edge": 64}, do_image_splitting=False)
SmolVLMProcessor(image_processor=images, tokenizer=tokenizer, video_processor=SmolVLMVideoProcessor(),
                 image_seq_len=4).save_pretrained(out)
