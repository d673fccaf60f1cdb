"""The compiled layer's on-disk cache is stamped by every module of the layer: an edit of the
pieces invalidates the driver that inlines them."""

import shutil

from ism_robot.kernels import _cache, driver, pieces


def test_the_kernels_are_cached_under_the_package_stamp():
    assert _cache.INSTALLED
    pieces.rms_index  # noqa: B018  (a cached kernel of another module than the driver)
    for dispatcher in (driver.control, pieces.rms_index):
        locator = dispatcher._cache._impl._locator
        assert getattr(type(locator), "_ism_robot", False), type(locator)
        assert locator.get_source_stamp() == (_cache.package_stamp(), ())


def test_a_compiled_function_elsewhere_in_the_package_is_stamped_by_the_layer_and_its_own_file():
    from ism_robot import metrics

    locator = metrics._filter_segments._cache._impl._locator
    assert getattr(type(locator), "_ism_robot", False), type(locator)
    layer, own = locator.get_source_stamp()
    assert layer == _cache.package_stamp() and own  # an edit of metrics.py or of the layer recompiles it


def test_editing_any_module_of_the_layer_changes_the_stamp(tmp_path):
    copy = tmp_path / "kernels"
    shutil.copytree(_cache.HERE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = _cache.package_stamp(copy)
    assert before == _cache.package_stamp()
    pieces_file = copy / "pieces.py"
    pieces_file.write_text(pieces_file.read_text() + "\n# an edit\n")
    assert _cache.package_stamp(copy) != before
