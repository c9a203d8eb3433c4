"""XLA CPU flags of the reproduction: 512-bit vectors only where the CPU has AVX-512."""

from hrijax.runner.cpu import has_avx512, prefer_wide_vectors

AVX512 = "processor\t: 0\nflags\t\t: fpu sse avx2 avx512f avx512dq\n"
AVX2 = "processor\t: 0\nflags\t\t: fpu sse avx2 avx512_fake\n"


def _cpuinfo(tmp_path, text):
    path = tmp_path / f"cpuinfo_{abs(hash(text))}"
    path.write_text(text)
    return path


def test_avx512_detected_from_the_flags_line(tmp_path):
    assert has_avx512(_cpuinfo(tmp_path, AVX512))
    assert not has_avx512(_cpuinfo(tmp_path, AVX2))  # a longer name is not avx512f
    assert not has_avx512(tmp_path / "missing")  # unreadable: no


def test_the_flag_is_added_once_and_a_user_setting_wins(tmp_path):
    info = _cpuinfo(tmp_path, AVX512)
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    assert prefer_wide_vectors(env, info)
    assert env["XLA_FLAGS"] == (
        "--xla_force_host_platform_device_count=2 --xla_cpu_prefer_vector_width=512"
    )
    assert not prefer_wide_vectors(env, info)  # already there: unchanged
    assert env["XLA_FLAGS"].count("vector_width") == 1
    mine = {"XLA_FLAGS": "--xla_cpu_prefer_vector_width=256"}
    assert not prefer_wide_vectors(mine, info)
    assert mine["XLA_FLAGS"] == "--xla_cpu_prefer_vector_width=256"
    empty = {}
    assert not prefer_wide_vectors(empty, _cpuinfo(tmp_path, AVX2))
    assert empty == {}
    assert prefer_wide_vectors(empty, info)
    assert empty["XLA_FLAGS"] == "--xla_cpu_prefer_vector_width=512"
