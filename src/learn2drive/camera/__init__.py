"""Cost-effective sensing (thesis ch. 5): a laser teacher labels camera windows, a camera-only
student learns from them.

``teacher`` (laser scans -> car boxes in the image), ``windows`` (boxes -> labelled windows), the
student's steps ``descriptors``, ``codebook``, ``coding``, ``classifiers``, assembled as one
:class:`StudentPipeline` (``student``) by :meth:`StudentConfig.pipeline`; ``modelfile`` (saved
students), ``detect`` (cars in whole frames: laser or sliding windows, NMS), ``dataset`` (the
labelled crop folders), ``experiments`` (Table 5.1, figs. 5.4, 5.7-5.9,
shift-aware model selection), ``figures``, ``jobs`` (the heavy stages sharded through
:mod:`learn2drive.parallel`); ``learn2drive camera ...`` on the command line.
"""

from learn2drive import _lazy

#: Where each public name lives; imported on first use (:mod:`learn2drive._lazy`), so that building
#: the ``learn2drive`` parser (which imports ``learn2drive.camera.cli``) imports no OpenCV.
_HOMES = {
    **dict.fromkeys(("CLASSIFIERS", "make_classifier"), "classifiers"),
    **dict.fromkeys(("THESIS_K", "Codebook"), "codebook"),
    **dict.fromkeys(("CODINGS", "PyramidCoder"), "coding"),
    **dict.fromkeys(("IMAGE_SUFFIXES", "CropSet", "load_crops"), "dataset"),
    **dict.fromkeys(("CarDetector", "Detections", "nms"), "detect"),
    **dict.fromkeys(
        (
            "DESCRIPTORS",
            "DETECTORS",
            "DescriptorExtractor",
            "FeatureSet",
            "as_gray",
            "dense_sift",
            "read_gray",
        ),
        "descriptors",
    ),
    **dict.fromkeys(
        (
            "N_JOBS",
            "PRESETS",
            "CodebookPatches",
            "CurveResult",
            "FolderScore",
            "FramingStats",
            "RunResult",
            "Score",
            "ShiftCVResult",
            "SplitData",
            "StudentConfig",
            "TableResult",
            "ViewpointCounts",
            "codebook_patches",
            "data_folders",
            "framing_stats",
            "label_noise_curve",
            "learning_curve",
            "load_split",
            "map_vs_exact",
            "segment_size_curve",
            "shift_cv",
            "table_5_1",
            "viewpoint_counts",
        ),
        "experiments",
    ),
    **dict.fromkeys(("SavedModel", "load_model", "save_model"), "modelfile"),
    "StudentPipeline": "student",
    **dict.fromkeys(("CameraModel", "box_iou", "teach_frame"), "teacher"),
    **dict.fromkeys(("WindowSet", "labelled_windows", "write_windows"), "windows"),
}

__all__ = sorted(_HOMES)

#: The part's other faces, imported on first use (``jobs``: the stages sharded through Dask).
_SUBMODULES = ("experiments", "figures", "jobs")

_lazy.package(__name__, _HOMES, _SUBMODULES)
