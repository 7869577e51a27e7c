"""rendering_check.py: rendering works here, and where it does not the error names the packages."""



def test_rendering_check_renders_here_and_names_the_packages_where_rendering_is_broken(monkeypatch):
    from minivista.rendering_check import SYSTEM_PACKAGES, check

    works, message = check()
    assert works, message
    assert "body pixels" in message
    monkeypatch.setenv("LIBGL_DRIVERS_PATH", "/nonexistent")  # Mesa finds no software rasteriser
    works, message = check()
    assert not works
    assert "does not work here" in message and "swrast" in message
    assert f"sudo apt-get install {' '.join(SYSTEM_PACKAGES)}" in message


def test_vtk_messages_drop_colour_codes_time_stamps_and_the_osmesa_advice():
    from minivista.rendering_check import vtk_messages

    stderr = ("\x1b[0m\x1b[33m2026-12-15 05:44:15.031 (   1.215s) [    7EFE13E1DB80]vtkOpenGLRenderWindow.c:691   WARN| "
              "Failed to create a vtkOpenGLRenderWindow subclass\x1b[0m\n"
              "2026-12-15 05:44:15.031 (   1.215s) [  7EFE]vtkOSOpenGLRenderWindow:150   WARN| libOSMesa not found.\n"
              "libEGL warning: no driver\nlibEGL warning: no driver\n")
    assert vtk_messages(stderr) == ["Failed to create a vtkOpenGLRenderWindow subclass", "libEGL warning: no driver"]
