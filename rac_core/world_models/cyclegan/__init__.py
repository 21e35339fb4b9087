"""The CycleGAN baseline: networks, translator checkpoints, the ``cyclegan`` world-model kind and
translation-quality figures. Training lives in :mod:`rac_core.training.cyclegan`."""

from rac_core.world_models.cyclegan.networks import (
    CycleGANSpec,
    PatchDiscriminator,
    ResnetGenerator,
)
from rac_core.world_models.cyclegan.quality import (
    TranslationQuality,
    translation_quality,
)
from rac_core.world_models.cyclegan.translator import (
    TRANSLATOR_FORMAT,
    Translator,
    TranslatorCheckpoint,
    load_translator,
    save_translator,
)

__all__ = [
    "TRANSLATOR_FORMAT",
    "CycleGANSpec",
    "PatchDiscriminator",
    "ResnetGenerator",
    "TranslationQuality",
    "Translator",
    "TranslatorCheckpoint",
    "load_translator",
    "save_translator",
    "translation_quality",
]
