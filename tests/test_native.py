"""The segmentation as a pymeshlab filter, called exactly as a pymeshlab user types it."""

import subprocess
import sys

import numpy as np
import pymeshlab
import pytest

import meshlab_spectral


def test_the_filter_is_a_meshset_method_after_import(sample_path):
    code = ("import pymeshlab, meshlab_spectral\n"
            "ms = pymeshlab.MeshSet()\n"
            f"ms.load_new_mesh({sample_path!r})\n"
            "out = ms.compute_segmentation_by_spectral_shape_index_per_face(segments=6)\n"
            "ms.compute_selection_by_condition_per_face(condselect='segment == 2')\n"
            "print(out['segments'], out['attribute'], ms.current_mesh().selected_face_number() > 0,\n"
            "      'compute_segmentation_by_spectral_shape_index_per_face' in dir(ms))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["6", "segment", "True", "True"]


def test_registration_is_idempotent_and_never_shadows_pymeshlab(monkeypatch):
    from meshlab_spectral.meshlab import native

    assert meshlab_spectral.register() == meshlab_spectral.register() == [native.FILTER_NAME]
    assert native.registered()
    # A name pymeshlab itself defines is refused.
    monkeypatch.setattr(native, "FILTERS", {"meshing_remove_null_faces": native.FILTERS[native.FILTER_NAME]})
    with pytest.raises(meshlab_spectral.ParameterError, match="not replacing"):
        native.register()
    assert not hasattr(pymeshlab.MeshSet.meshing_remove_null_faces, native._MARK)


def test_the_method_takes_pymeshlab_style_parameters_and_checks_them(sample_path):
    meshlab_spectral.register()
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(sample_path)
    out = ms.compute_segmentation_by_spectral_shape_index_per_face(
        segments=4, curvaturemethod="discrete", splitlayers=True, min_fraction=0.01)
    assert out["segments"] == 4 and len(out["layer_ids"]) == 4 and ms.mesh_number() == 5
    ms.set_current_mesh(0)
    again = ms.compute_segmentation_by_spectral_shape_index_per_face(segments=3)
    assert again["attribute"] == "segment_2"
    assert np.unique(ms.current_mesh().face_custom_scalar_attribute_array("segment_2")).size == 3
    with pytest.raises(meshlab_spectral.ParameterError, match="unknown parameter"):
        ms.compute_segmentation_by_spectral_shape_index_per_face(segmentz=3)
    with pytest.raises(meshlab_spectral.ParameterError, match="segments must be"):
        ms.compute_segmentation_by_spectral_shape_index_per_face(segments=-1)


def test_apply_filter_drop_in_reaches_both_kinds_of_filter(sample_path):
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(sample_path)
    out = meshlab_spectral.apply_filter(ms, "compute_segmentation_by_spectral_shape_index_per_face",
                                        segments=5)
    assert out["segments"] == 5
    geo = meshlab_spectral.apply_filter(ms, "get_geometric_measures")
    assert "surface_area" in geo
    assert meshlab_spectral.apply_filter(ms, "meshing_remove_unreferenced_vertices") is None


def test_script_drop_ins_run_a_chain_with_the_package_filter(sample_path, tmp_path):
    rec = pymeshlab.MeshSet()
    rec.load_new_mesh(sample_path)
    rec.meshing_remove_duplicate_vertices()
    rec.save_filter_script(str(tmp_path / "native.mlx"))
    from meshlab_spectral.meshlab import mlx

    mlx.compose(str(tmp_path / "chain.mlx"), str(tmp_path / "native.mlx"),
                mlx.segment_filter_xml(4))
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(sample_path)
    with pytest.raises(meshlab_spectral.ScriptError, match="no filter script loaded"):
        meshlab_spectral.apply_filter_script(ms)
    meshlab_spectral.load_filter_script(ms, tmp_path / "chain.mlx")
    out = meshlab_spectral.apply_filter_script(ms)
    assert out[-1].segmentation.n_segments == 4
    assert np.unique(ms.current_mesh().face_scalar_array()).size == 4
    meshlab_spectral.clear_filter_script(ms)
    with pytest.raises(meshlab_spectral.ScriptError):
        meshlab_spectral.apply_filter_script(ms)
    # pymeshlab's own apply_filter_script cannot run the package's filter; ours can.
    with pytest.raises(meshlab_spectral.ScriptError, match="no such script"):
        meshlab_spectral.load_filter_script(ms, tmp_path / "missing.mlx")


def test_the_method_refuses_strings_for_flags_and_takes_numpy_integers(sample_path):
    # color="false" and splitlayers="no" were taken as true (a non-empty string), attribute=5
    # ended in an AttributeError, numpy integers were "not an integer" and np.uint8 overflowed.
    meshlab_spectral.register()
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(sample_path)
    for bad, needle in ((dict(color="false"), "color must be True or False"),
                        (dict(splitlayers="no"), "split_layers must be True or False"),
                        (dict(quality=1), "quality must be True or False"),
                        (dict(attribute=5), "must be a muparser identifier")):
        with pytest.raises(meshlab_spectral.ParameterError, match=needle):
            ms.compute_segmentation_by_spectral_shape_index_per_face(segments=3, **bad)
    assert ms.mesh_number() == 1
    with pytest.raises(Exception):  # nothing was written before the refusal
        ms.current_mesh().face_custom_scalar_attribute_array("segment")
    for count in (np.int64(3), np.uint8(3)):
        out = ms.compute_segmentation_by_spectral_shape_index_per_face(
            segments=count, color=np.bool_(False))
        assert out["segments"] == 3


def test_results_print_in_a_screenful_not_every_face(sample_path):
    # The dataclasses' own repr printed every per-face array: 60 kB for the README's example.
    from meshlab_spectral.meshlab.filter import apply

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(sample_path)
    text = repr(apply(ms, 4))
    assert len(text) < 3000, len(text)
    assert "labels=array(shape=(9408,), dtype=int64)" in text and "n_chosen=4" in text
