import glob
import os

import numpy as np
import pymeshlab
import pytest

import meshlab_spectral as mls
from meshlab_spectral import ScriptError
from meshlab_spectral.meshlab import mlx
from meshlab_spectral.cli import main
from meshlab_spectral.testing import synthetic
from meshlab_spectral.meshlab.filter import palette

from conftest import hue_matches

ROOT = os.path.join(os.path.dirname(__file__), "..")


@pytest.fixture
def ms(sample_path):
    m = pymeshlab.MeshSet()
    m.load_new_mesh(sample_path)
    return m


def test_apply_writes_back_and_keeps_everything_else(ms, sample_path):
    ms.compute_color_by_function_per_vertex(x="x*100+100", y="50", z="y*100+100")
    ms.compute_selection_by_condition_per_face(condselect="fi < 100")
    ms.load_new_mesh(sample_path)          # a second layer
    ms.set_current_mesh(0)
    m = ms.current_mesh()
    before = dict(v=m.vertex_matrix(), f=m.face_matrix(), vc=m.vertex_color_matrix(),
                  vn=m.vertex_normal_matrix(), sel=m.face_selection_array())
    res = mls.apply(ms, n_segments=6)
    m = ms.current_mesh()
    assert ms.current_mesh_id() == 0 and ms.mesh_number() == 2
    assert np.array_equal(m.vertex_matrix(), before["v"])
    assert np.array_equal(m.face_matrix(), before["f"])
    assert np.array_equal(m.vertex_color_matrix(), before["vc"])
    assert np.array_equal(m.vertex_normal_matrix(), before["vn"])
    assert np.array_equal(m.face_selection_array(), before["sel"])
    labels = res.segmentation.labels
    assert np.array_equal(m.face_scalar_array(), labels)
    assert np.array_equal(m.face_custom_scalar_attribute_array("segment"), labels)
    si = m.face_custom_scalar_attribute_array("segment_si")
    assert np.all((si == -1) | ((si >= 0) & (si <= 1)))
    colors = np.round(m.face_color_matrix()[:, :3] * 255).astype(int)
    assert np.array_equal(colors, palette(6)[labels].astype(int))
    assert len({tuple(c) for c in colors}) == 6


def test_repeated_runs_get_new_attribute_names(ms):
    a = mls.apply(ms, n_segments=3)
    b = mls.apply(ms, n_segments=5)
    assert a.attributes["label"] == "segment" and b.attributes["label"] == "segment_2"
    m = ms.current_mesh()
    assert m.face_custom_scalar_attribute_array("segment").max() == 2
    assert m.face_custom_scalar_attribute_array("segment_2").max() == 4
    ms.compute_selection_by_condition_per_face(condselect="segment_2 == 4")
    assert ms.current_mesh().selected_face_number() == int((b.segmentation.labels == 4).sum())


def test_chain_select_by_quality_delete_save_reload(ms, tmp_path):
    res = mls.apply(ms, n_segments=6)
    labels = res.segmentation.labels
    n = len(labels)
    ms.compute_selection_by_condition_per_face(condselect="fq == 2")
    ms.meshing_remove_selected_faces()
    out = str(tmp_path / "cut.ply")
    mls.save_meshset(ms, out)
    back = pymeshlab.MeshSet()
    back.load_new_mesh(out)
    mb = back.current_mesh()
    assert mb.face_number() == n - int((labels == 2).sum())
    # PLY keeps face quality and colour
    assert np.array_equal(mb.face_scalar_array(), labels[labels != 2])
    assert np.allclose(mb.face_color_matrix()[:, :3] * 255, palette(6)[labels[labels != 2]], atol=0.5)


def test_split_layers_adds_one_layer_per_segment(ms):
    res = mls.apply(ms, n_segments=4, split_layers=True)
    assert ms.mesh_number() == 5 and ms.current_mesh_id() == res.mesh_id
    counts = [ms.mesh(i).face_number() for i in res.layer_ids]
    assert counts == np.bincount(res.segmentation.labels).tolist()
    assert set(ms.mesh(res.layer_ids[2]).face_scalar_array()) == {2.0}


def textured_obj(folder):
    """A textured, vertex-coloured box as OBJ + MTL + PNG."""
    import matplotlib.pyplot as plt
    v, f = synthetic.uv_sphere(1.0, 12, 16)
    plt.imsave(str(folder / "tex.png"), np.random.default_rng(0).random((8, 8, 3)))
    (folder / "box.mtl").write_text("newmtl m0\nmap_Kd tex.png\n")
    lines = ["mtllib box.mtl"]
    for i, p in enumerate(v):
        lines.append(f"v {p[0]} {p[1]} {p[2]} {i % 2} 0.5 {1 - i % 2}")
    for i, p in enumerate(v):
        lines.append(f"vt {(p[0] + 1) / 2} {(p[2] + 1) / 2}")
    lines.append("usemtl m0")
    for t in f:
        a, b, c = t + 1
        lines.append(f"f {a}/{a} {b}/{b} {c}/{c}")
    (folder / "box.obj").write_text("\n".join(lines) + "\n")
    return str(folder / "box.obj")


def test_texture_coordinates_and_vertex_colours_survive(tmp_path):
    path = textured_obj(tmp_path)
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(path)
    m = ms.current_mesh()
    assert m.has_wedge_tex_coord() and m.has_vertex_color()
    tex, vc = m.wedge_tex_coord_matrix(), m.vertex_color_matrix()
    mls.apply(ms, n_segments=3)
    m = ms.current_mesh()
    assert np.array_equal(m.wedge_tex_coord_matrix(), tex)
    assert np.array_equal(m.vertex_color_matrix(), vc)
    assert m.texture_number() == 1


def test_segment_layers_carry_textures_and_leave_the_source_alone(tmp_path):
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(textured_obj(tmp_path))
    ms.compute_selection_by_condition_per_face(condselect="fi < 10")
    src = ms.current_mesh()
    fsel, vsel = src.face_selection_array().copy(), src.vertex_selection_array().copy()
    res = mls.apply(ms, n_segments=3, split_layers=True, forced_balance=None)
    assert ms.mesh_number() == 4 and ms.current_mesh_id() == res.mesh_id
    src = ms.current_mesh()
    assert np.array_equal(src.face_selection_array(), fsel)
    assert np.array_equal(src.vertex_selection_array(), vsel)
    counts = np.bincount(res.segmentation.labels)
    for i, layer in enumerate(res.layer_ids):
        part = ms.mesh(layer)
        assert part.label() == "box.obj_seg%d" % i
        assert part.face_number() == counts[i]
        assert part.texture_number() == 1 and part.has_wedge_tex_coord() and part.has_vertex_color()
        assert set(part.face_scalar_array()) == {float(i)}
        # the part's wedge texture coordinates are the source's for the same faces
        idx = np.flatnonzero(res.segmentation.labels == i)
        want = src.wedge_tex_coord_matrix().reshape(-1, 3, 2)[idx]
        assert np.allclose(part.wedge_tex_coord_matrix().reshape(-1, 3, 2), want)


@pytest.mark.parametrize("script", sorted(glob.glob(os.path.join(ROOT, "filter_scripts", "*.mlx"))))
def test_every_bundled_filter_script_runs(script, sample_path, tmp_path):
    out = tmp_path / "out.ply"
    assert main(["run", script, sample_path, str(out), "-q"]) == 0
    back = pymeshlab.MeshSet()
    back.load_new_mesh(str(out))
    n = back.current_mesh().face_number()
    name = os.path.basename(script)
    if name == "segment_delete_part.mlx":
        assert 0 < n < 9408
    elif name == "segment_split_layers.mlx":
        parts = sorted(tmp_path.glob("human_part*.ply"))
        assert len(parts) == 5
        total = 0
        for p in parts:
            x = pymeshlab.MeshSet()
            x.load_new_mesh(str(p))
            total += x.current_mesh().face_number()
        assert total == 9408
    else:
        labels = np.loadtxt(tmp_path / "segments.seg", dtype=int)
        assert labels.shape == (n,) and labels.max() >= 1


def test_script_with_typo_names_the_line_and_writes_nothing(sample_path, tmp_path, capsys):
    bad = tmp_path / "bad.mlx"
    bad.write_text('<!DOCTYPE FilterScript>\n<FilterScript>\n'
                   ' <filter name="Spectral Shape Index Segmentation">\n'
                   '  <Param name="Segments" type="RichInt" value="4"/>\n'
                   ' </filter>\n'
                   ' <filter name="Save Segmentation Labels">\n'
                   '  <Param name="FileName" type="RichSaveFile" value="x.seg"/>\n'
                   ' </filter>\n'
                   ' <filter name="Conditional Face Selectoin">\n'
                   '  <Param name="condSelect" type="RichString" value="fq == 0"/>\n'
                   ' </filter>\n</FilterScript>\n')
    out = tmp_path / "out.ply"
    assert main(["run", str(bad), sample_path, str(out)]) == 4
    err = capsys.readouterr().err
    assert "line 9" in err and "Conditional Face Selectoin" in err
    assert "did you mean 'Conditional Face Selection'" in err  # MeshLab's name, usable in a script
    assert not out.exists() and not (tmp_path / "x.seg").exists()


def test_script_validation_messages(tmp_path):
    def check(body, *needles):
        p = tmp_path / "s.mlx"
        p.write_text("<!DOCTYPE FilterScript>\n<FilterScript>\n" + body + "\n</FilterScript>\n")
        with pytest.raises(ScriptError) as e:
            mlx.load_script(str(p))
        for n in needles:
            assert n in str(e.value)
    check(' <filter name="Spectral Shape Index Segmentation">\n  <Param name="Segmnts" value="3"/>\n </filter>',
          "line 4", "Segmnts", "did you mean Segments")
    check(' <filter name="Spectral Shape Index Segmentation">\n  <Param name="Segments" type="RichInt" value="three"/>\n </filter>',
          "line 4", "not a valid RichInt")
    check(' <filter name="Remeshing: Isotropic Explicit Remeshing">\n  <Param name="Iteratons" type="RichInt" value="3"/>\n </filter>',
          "line 4", "Iteratons", "iterations")
    check(' <filter name="Import Raster">\n  <Param name="File" type="RichFileOpen" value="nope.png"/>\n </filter>',
          "line 3")
    check(' <filter name="Remove Duplicate Vertices">', "malformed XML")
    with pytest.raises(ScriptError, match="no such script"):
        mlx.load_script(str(tmp_path / "missing.mlx"))


def test_pymeshlab_saved_script_runs_unchanged_and_compose_replays(sample_path, tmp_path):
    rec = pymeshlab.MeshSet()
    rec.load_new_mesh(sample_path)
    rec.meshing_remove_duplicate_vertices()
    rec.compute_scalar_by_function_per_face(q="x0+y1")
    native = str(tmp_path / "native.mlx")
    rec.save_filter_script(native)
    # a script saved by pymeshlab runs through the runner as it is
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(sample_path)
    mlx.run_script(mlx.load_script(native), ms)
    assert np.allclose(ms.current_mesh().face_scalar_array(), rec.current_mesh().face_scalar_array())
    # record a chain with the package filter and replay it
    chain = str(tmp_path / "chain.mlx")
    mlx.compose(chain, native, mlx.segment_filter_xml(5, preset="paper"))
    ms2 = pymeshlab.MeshSet()
    ms2.load_new_mesh(sample_path)
    out = mlx.run_script(mlx.load_script(chain), ms2)
    direct = pymeshlab.MeshSet()
    direct.load_new_mesh(sample_path)
    direct.meshing_remove_duplicate_vertices()
    ref = mls.apply(direct, n_segments=5, preset="paper")
    assert np.array_equal(out[-1].segmentation.labels, ref.segmentation.labels)


def test_mlx_segment_filter_round_trips_a_null_option(sample_path, tmp_path):
    # forced_balance=None switches forced cuts off; it must reach segment() as None.
    path = str(tmp_path / "s.mlx")
    mlx.compose(path, mlx.segment_filter_xml(4, forced_balance=None))
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(sample_path)
    out = mlx.run_script(mlx.load_script(path), ms)
    assert out[-1].segmentation.params["forced_balance"] is None
    ref = mls.apply(_loaded(sample_path), n_segments=4,
                    forced_balance=None)
    assert np.array_equal(out[-1].segmentation.labels, ref.segmentation.labels)


def _loaded(path):
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(path)
    return ms


def test_empty_meshset_is_refused_not_crashed(tmp_path):
    p = tmp_path / "s.mlx"
    p.write_text('<FilterScript>\n <filter name="Remove Duplicate Vertices"/>\n</FilterScript>\n')
    with pytest.raises(ScriptError, match="empty"):
        mlx.run_script(mlx.load_script(str(p)), pymeshlab.MeshSet())


def test_cli_segment_outputs_and_exit_codes(sample_path, tmp_path, capsys):
    out, seg, js = tmp_path / "o.ply", tmp_path / "o.seg", tmp_path / "o.json"
    assert main(["segment", sample_path, str(out), "-k", "7", "--seg", str(seg), "--json", str(js), "-q"]) == 0
    labels = np.loadtxt(seg, dtype=int)
    back = pymeshlab.MeshSet()
    back.load_new_mesh(str(out))
    assert np.array_equal(back.current_mesh().face_scalar_array(), labels)
    assert labels.max() == 6
    # never overwrite without --overwrite
    assert main(["segment", sample_path, str(out), "-k", "7", "-q"]) == 5
    assert main(["segment", sample_path, str(sample_path), "-k", "7", "-q"]) == 5
    # bad input: exit 3 with the file named
    bad = tmp_path / "bad.off"
    bad.write_text("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 1 7\n")
    assert main(["segment", str(bad), str(tmp_path / "x.ply"), "-q"]) == 3
    err = capsys.readouterr().err
    assert "bad.off" in err and "missing vertices" in err
    assert not (tmp_path / "x.ply").exists()
    assert main(["info", sample_path]) == 0
    assert main(["segment", sample_path, str(tmp_path / "y.ply"), "-o", "colour=1", "-q"]) == 2


def test_cli_render_draws_the_colours_in_the_file(sample_path, tmp_path):
    seg = tmp_path / "seg4.ply"
    assert main(["segment", sample_path, str(seg), "-k", "4", "-q"]) == 0
    out = tmp_path / "r.png"
    assert main(["render", str(seg), str(out), "-q"]) == 0
    pal = palette(6)
    drawn = [hue_matches(out, c) for c in pal]
    # the four segment colours are drawn, the fifth and sixth palette colours are not
    assert min(drawn[:4]) > 200 and max(drawn[4:]) < 20, drawn
    # --segment segments again: asked for 6, six colours appear
    out6 = tmp_path / "r6.png"
    assert main(["render", str(seg), str(out6), "--segment", "-k", "6", "-q"]) == 0
    assert min(hue_matches(out6, c) for c in pal) > 100
    # an unsegmented mesh has no colours to draw: a clear error, no picture
    assert main(["render", sample_path, str(tmp_path / "none.png"), "-q"]) == 3
    assert not (tmp_path / "none.png").exists()


def test_outputs_get_normal_permissions(tmp_path):
    from meshlab_spectral.meshlab.fileio import write_seg
    out = tmp_path / "a.seg"
    write_seg([0, 1, 1], str(out))
    umask = os.umask(0)
    os.umask(umask)
    assert (out.stat().st_mode & 0o777) == (0o666 & ~umask)
    assert out.read_text().split() == ["0", "1", "1"]


def test_interrupt_exits_130_and_leaves_no_output(sample_path, tmp_path, monkeypatch, capsys):
    from meshlab_spectral.meshlab import filter as mfilter

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(mfilter, "apply", interrupted)
    assert main(["segment", sample_path, str(tmp_path / "o.ply"), "-q"]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_batch_memory_limit_fails_the_mesh_not_the_batch(sample_path, tmp_path):
    import shutil as sh
    (tmp_path / "in").mkdir()
    sh.copy(sample_path, tmp_path / "in" / "m.ply")
    # 300 MiB of address space is not enough to import numpy, scipy and pymeshlab.
    code = main(["batch", str(tmp_path / "in"), str(tmp_path / "out"), "-k", "3", "-j", "1",
                 "--memory-limit", "300", "-q"])
    assert code == 1
    text = (tmp_path / "out" / "failures.txt").read_text()
    assert "m.ply" in text and ("out of memory (limit 300" in text or "died" in text), text
