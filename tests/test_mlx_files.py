"""Files an MLX script reads and writes: decided by what pymeshlab will do, checked at writing time."""

import os
import re

import pytest

pymeshlab = pytest.importorskip("pymeshlab")

from meshlab_spectral.meshlab import io as msio  # noqa: E402
from meshlab_spectral.meshlab import mlx  # noqa: E402


def test_file_parameter_table_agrees_with_pymeshlab(tmp_path):
    # Every entry names a filter and parameter pymeshlab has (a renamed one would silently
    # stop being checked), and where a filter runs on a probe, pymeshlab's own recording of
    # the step gives the parameter the type of the table.
    probe = pymeshlab.MeshSet()
    probe.create_tetrahedron()
    for (native, param), _ in mlx.NATIVE_FILE_PARAMS.items():
        assert param in probe.filter_parameter_values(native), (native, param)
    mesh = tmp_path / "t.ply"
    probe.save_current_mesh(str(mesh))
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(mesh))
    ms.apply_filter("nxs_build", input_file=str(mesh), output_file=str(tmp_path / "t.nxs"))
    ms.apply_filter("nxs_compress", input_file=str(tmp_path / "t.nxs"),
                    output_file=str(tmp_path / "t.nxz"))
    ms.save_filter_script(str(tmp_path / "rec.mlx"))
    text = (tmp_path / "rec.mlx").read_text()
    recorded = {}
    for native, body in (("nxs_build", text.split('name="NXS Build"')[1].split("</filter>")[0]),
                         ("nxs_compress", text.split('name="NXS Compress"')[1].split("</filter>")[0])):
        for param in re.findall(r"<Param [^>]*>", body):
            name = re.search(r'name="([^"]+)"', param).group(1).lower()
            recorded[(native, name)] = re.search(r'type="([^"]+)"', param).group(1)
    checked = [k for k in mlx.NATIVE_FILE_PARAMS if k in recorded]
    assert len(checked) == 4
    for key in checked:
        assert recorded[key] == mlx.NATIVE_FILE_PARAMS[key], key


def _script(tmp_path, body):
    p = tmp_path / "s.mlx"
    p.write_text("<!DOCTYPE FilterScript>\n<FilterScript>\n" + body + "\n</FilterScript>\n")
    return p


def test_open_file_types_of_both_spellings_are_resolved_and_checked(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    (work / "tex.png").write_bytes(b"")
    for spelling in mlx.OPEN_TYPES:
        s = mlx.load_script(_script(tmp_path, ' <filter name="Set Texture">\n'
                                    f'  <Param name="textName" type="{spelling}" value="tex.png"/>'
                                    '\n </filter>'), work)
        assert str(work / "tex.png") in s.steps[0].xml  # absolute: not the working directory's
        with pytest.raises(mlx.ScriptError, match="does not exist"):
            mlx.load_script(_script(tmp_path, ' <filter name="Set Texture">\n'
                                    f'  <Param name="textName" type="{spelling}" value="no.png"/>'
                                    '\n </filter>'), work)


def test_segment_layers_go_into_the_checked_folder_when_it_is_swapped_for_a_link(tmp_path,
                                                                                 monkeypatch):
    # The layers' paths are checked once; replacing OUT's folder by a link after the first
    # layer used to send the others through the link (9 of 12 elsewhere, exit 0).
    from meshlab_spectral.testing import synthetic

    work, elsewhere = tmp_path / "work", tmp_path / "elsewhere"
    work.mkdir()
    elsewhere.mkdir()
    V, F = synthetic.sphere_chain(3, n_rings=40, n_around=16)[:2]
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(V, F), "chain")
    script = _script(tmp_path, ' <filter name="Spectral Shape Index Segmentation">\n'
                     '  <Param name="Segments" type="RichInt" value="3"/>\n'
                     '  <Param name="SplitLayers" type="RichBool" value="true"/>\n </filter>\n'
                     ' <filter name="Save Segment Layers">\n'
                     '  <Param name="Pattern" value="p{i}.ply"/>\n </filter>')
    real_save = msio.save_meshset
    calls = []

    def save_then_swap(ms_, path, **kw):
        real_save(ms_, path, **kw)
        calls.append(path)
        if len(calls) == 1:  # the attacker's move, between two layers
            os.rename(work, tmp_path / "moved")
            os.symlink(elsewhere, work)

    monkeypatch.setattr(msio, "save_meshset", save_then_swap)
    out = mlx.run_script(mlx.load_script(script, work), ms)
    assert [os.path.basename(p) for p in out[1]] == ["p0.ply", "p1.ply", "p2.ply"]
    assert list(elsewhere.iterdir()) == []
    assert sorted(p.name for p in (tmp_path / "moved").iterdir()) == ["p0.ply", "p1.ply", "p2.ply"]


def test_pymeshlab_is_asked_about_an_unknown_filter_name_once_per_process(tmp_path, monkeypatch):
    import subprocess

    from meshlab_spectral.errors import ScriptError
    from meshlab_spectral.meshlab import mlx
    from meshlab_spectral.meshlab.mlx.names import _pymeshlab_knows

    calls = []

    def fake_run(cmd, **kwargs):
        calls.append(cmd[-1])
        return subprocess.CompletedProcess(cmd, 17, b"", b"")  # 17: pymeshlab has no such filter

    _pymeshlab_knows.cache_clear()
    monkeypatch.setattr(subprocess, "run", fake_run)
    script = tmp_path / "s.mlx"
    script.write_text('<!DOCTYPE FilterScript>\n<FilterScript>\n'
                      ' <filter name="Quux The Unheard Of Filter"/>\n'
                      ' <filter name="Quux The Unheard Of Filter"/>\n</FilterScript>\n')
    for _ in range(2):
        with pytest.raises(ScriptError, match="line 3.*Quux The Unheard Of Filter"):
            mlx.load_script(str(script))
    assert calls == ["Quux The Unheard Of Filter"]
    _pymeshlab_knows.cache_clear()
