"""Tests of the Python bindings over the C ABI (run by tests/python_binding.rs)."""

import threading
import unittest

import numpy as np

import grainmat as gm

ELASTIC = """
[law]
kind = "linear_elastic"
young = 2e8
poisson = 0.25
initial_stress = [-1e5, -2e5, 0.0]
"""

DP = {
    "tangent": "consistent",
    "law": {"kind": "drucker_prager", "young": 1e8, "poisson": 0.3, "friction_angle": 30.0,
            "cohesion": 1e4, "hardening": 1e6, "initial_stress": [-1e5, -1e5, 0.0]},
}


def plane_strain(E, nu):
    c = E / ((1 + nu) * (1 - 2 * nu))
    return np.array([[c * (1 - nu), c * nu, 0], [c * nu, c * (1 - nu), 0], [0, 0, E / (2 * (1 + nu))]])


class Elastic(unittest.TestCase):
    def test_exact_plane_strain_stress_and_tangent(self):
        m = gm.Model(ELASTIC)
        self.assertEqual(m.law, "linear_elastic")
        self.assertEqual(m.state_names[:2], ["p", "q"])
        self.assertEqual(gm.abi_version() // 100 % 100, int(gm.version().split(".")[1]))
        p = m.point(0)
        de = np.array([1e-4, -2e-4, 3e-4])
        s, t, r = p.update(de)
        D = plane_strain(2e8, 0.25)
        np.testing.assert_allclose(t, D, rtol=1e-13)
        np.testing.assert_allclose(s, np.array([-1e5, -2e5, 0.0]) + D @ de, rtol=1e-13)
        self.assertEqual(r, 1.0)
        st = p.state_dict()
        self.assertAlmostEqual(st["p"], -0.5 * (s[0] + s[1]), delta=1e-9 * abs(st["p"]))
        p.revert()
        np.testing.assert_array_equal(p.stress(), [-1e5, -2e5, 0.0])
        self.assertEqual(p.particles().shape, (0, 3))
        self.assertEqual(p.contacts().shape, (0, 5))


class CriticalBand(unittest.TestCase):
    def test_elastic_is_elliptic_and_a_soft_shear_mode_is_found(self):
        E, nu = 2e8, 0.25
        mu, lam = E / (2 * (1 + nu)), E * nu / ((1 + nu) * (1 - 2 * nu))
        det, _, _ = gm.critical_band(plane_strain(E, nu))
        self.assertAlmostEqual(det, (lam + 2 * mu) * mu, delta=1e-9 * (lam + 2 * mu) * mu)
        soft = np.array([[120e6, 30e6, 0], [30e6, 80e6, 0], [0, 0, -2e6]])
        det, normal, incl = gm.critical_band(soft)
        self.assertAlmostEqual(det, 120e6 * -2e6, delta=1e-6 * 240e12)
        self.assertAlmostEqual(normal, 0.0)
        self.assertAlmostEqual(incl, 90.0)
        with self.assertRaises(gm.GrainmatError) as e:
            gm.critical_band(soft, step_deg=0.0)
        self.assertEqual(e.exception.status, gm.ERR_INVALID_INPUT)
        with self.assertRaises(ValueError):
            gm.critical_band(np.zeros(3))


class Errors(unittest.TestCase):
    def test_unknown_key_is_named(self):
        with self.assertRaises(gm.GrainmatError) as cm:
            gm.Model(ELASTIC + "youngs = 1\n")
        self.assertEqual(cm.exception.status, gm.ERR_INVALID_SCENE)
        self.assertIn("youngs", cm.exception.message)

    def test_nan_and_too_large_increments_leave_state(self):
        p = gm.Model(DP).point(1)
        s0, _, _ = p.update([-1e-3, 5e-4, 2e-3])
        p.commit()
        saved = p.save()
        for bad, status in (([np.nan, 0, 0], gm.ERR_INVALID_INPUT), ([0, np.inf, 0], gm.ERR_INVALID_INPUT),
                            ([0, 0, 5.0], gm.ERR_INCREMENT_TOO_LARGE)):
            with self.assertRaises(gm.GrainmatError) as cm:
                p.update(bad)
            self.assertEqual(cm.exception.status, status)
            self.assertEqual(gm.is_retryable(status), status == gm.ERR_INCREMENT_TOO_LARGE)
        with self.assertRaises(gm.GrainmatError):
            p.update([0, 0, 0], tangent=9)
        self.assertEqual(p.save(), saved)
        np.testing.assert_array_equal(p.stress(), s0)

    def test_status_table_is_the_librarys(self):
        lib = gm._lib
        for code, name in gm.STATUS_NAMES.items():
            self.assertEqual(lib.gm_status_name(code).decode(), name)
            self.assertEqual(bool(lib.gm_status_is_retryable(code)), code in gm.RETRYABLE, name)
        self.assertEqual(lib.gm_status_name(len(gm.STATUS_NAMES)).decode(), "GM_UNKNOWN_STATUS")

    def test_corrupt_truncated_and_wrong_law_buffers(self):
        m = gm.Model(DP)
        data = bytearray(m.point(0).save())
        bad = bytearray(data)
        bad[len(bad) // 2] ^= 0xFF
        for buf, status in ((bytes(bad), gm.ERR_CORRUPT_DATA), (bytes(data[:-3]), gm.ERR_CORRUPT_DATA),
                            (b"", gm.ERR_CORRUPT_DATA)):
            with self.assertRaises(gm.GrainmatError) as cm:
                m.load(buf)
            self.assertEqual(cm.exception.status, status)
        with self.assertRaises(gm.GrainmatError) as cm:
            gm.Model(ELASTIC).load(bytes(data))
        self.assertEqual(cm.exception.status, gm.ERR_VERSION_MISMATCH)
        self.assertIn("drucker_prager", cm.exception.message)

    def test_messages_are_per_thread(self):
        try:
            gm.Model("[law]\nkind = \"granite\"\n")
        except gm.GrainmatError as e:
            self.assertIn("granite", e.message)
        seen = []
        t = threading.Thread(target=lambda: seen.append(gm._last_error()))
        t.start()
        t.join()
        self.assertEqual(seen, [""])
        self.assertIn("granite", gm._last_error())


class DruckerPrager(unittest.TestCase):
    def test_consistent_tangent_is_the_derivative(self):
        p = gm.Model(DP).point(0)
        de = np.array([-2e-3, 1e-3, 3e-3])
        s, t, _ = p.update(de)
        self.assertEqual(p.state_dict()["plastic"], 1.0)
        h = 1e-8
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            sp, _, _ = p.update(de + e)
            sm, _, _ = p.update(de - e)
            np.testing.assert_allclose((sp - sm) / (2 * h), t[:, j], atol=1e-5 * np.abs(t).max())
        _, te, _ = p.update(de, tangent="elastic")
        np.testing.assert_allclose(te, plane_strain(1e8, 0.3), rtol=1e-12)

    def test_batch_equals_singles_and_save_load_continues(self):
        m = gm.Model(DP)
        rng = np.random.default_rng(4)
        n = 40
        bp = [m.point(k) for k in range(n)]
        sp = [m.point(k) for k in range(n)]
        for step in range(3):
            de = rng.uniform(-1e-3, 1e-3, size=(n, 3))
            s, t, r, each = m.update_batch(bp, de)
            self.assertTrue(np.all(each == 0))
            for k in range(n):
                s1, t1, r1 = sp[k].update(de[k])
                self.assertEqual(s1.tobytes(), s[k].tobytes())
                self.assertEqual(t1.tobytes(), t[k].tobytes())
                self.assertEqual(r1, r[k])
                sp[k].commit()
            m.commit_batch(bp)
        # A failing point in a batch: its own status; the others are fine.
        de = rng.uniform(-1e-4, 1e-4, size=(n, 3))
        de[3, 0] = np.nan
        s, t, r, each = m.update_batch(bp, de, raise_on_error=False)
        self.assertEqual(each[3], gm.ERR_INVALID_INPUT)
        self.assertTrue(np.isnan(s[3]).all())
        self.assertTrue(np.all(np.delete(each, 3) == 0))
        with self.assertRaises(gm.GrainmatError):
            m.update_batch(bp, de)
        m.revert_batch(bp)
        # Save/load continuation is bitwise identical.
        q = m.load(bp[0].save())
        for _ in range(3):
            de = rng.uniform(-1e-3, 1e-3, size=3)
            a = bp[0].update(de)
            b = q.update(de)
            self.assertEqual(a[0].tobytes(), b[0].tobytes())
            self.assertEqual(a[1].tobytes(), b[1].tobytes())
            bp[0].commit()
            q.commit()
        self.assertEqual(bp[0].save(), q.save())


class DemRve(unittest.TestCase):
    def test_tiny_rve_batch_save_load_and_geometry(self):
        m = gm.Model('[law]\nkind = "dem_rve"\n[law.rve.particles]\ncount = 150\n')
        self.assertEqual(m.law, "dem_rve")
        self.assertIn("void_ratio", m.state_names)
        self.assertEqual(m.warnings, [])
        soft = gm.Model('[law]\nkind = "dem_rve"\n[law.rve.particles]\ncount = 40\n'
                        '[law.rve.contact]\nec = 2.5e7\n')
        self.assertEqual(len(soft.warnings), 1)
        self.assertIn("mean overlap", soft.warnings[0])
        pts = [m.point(k) for k in range(3)]
        twin = [m.point(k) for k in range(3)]
        de = np.array([[-1e-4, 0, 0], [0, -1e-4, 5e-5], [5e-5, -5e-5, 0]])
        s, t, r, each = m.update_batch(pts, de)
        for k in range(3):
            s1, t1, r1 = twin[k].update(de[k])
            self.assertEqual(s1.tobytes(), s[k].tobytes())
            self.assertEqual(t1.tobytes(), t[k].tobytes())
        m.commit_batch(pts)
        xyr = pts[0].particles()
        self.assertEqual(xyr.shape, (150, 3))
        self.assertTrue(np.all(xyr[:, 2] > 0))
        self.assertEqual(pts[0].contacts().shape[1], 5)
        q = m.load(pts[1].save())
        a = pts[1].update([-1e-4, 1e-4, 0])
        b = q.update([-1e-4, 1e-4, 0])
        self.assertEqual(a[0].tobytes(), b[0].tobytes())
        self.assertGreater(pts[1].state_dict()["p"], 0.0)
        full = pts[1].state()
        for i, name in enumerate(m.state_names):
            self.assertEqual(pts[1].state_value(name), full[i])
        self.assertGreater(pts[1].state_value("dem_steps"), 0.0)
        with self.assertRaises(gm.GrainmatError):
            pts[1].state_value(len(m.state_names))


if __name__ == "__main__":
    unittest.main()


class BatchStatus(unittest.TestCase):
    """update_batch(raise_on_error=False) must never turn an error into a silent success."""

    def test_repeated_point_is_refused_even_without_raise(self):
        m = gm.Model(DP)
        p = m.point(0)
        q = m.point(1)
        s0 = p.stress().copy()
        for raise_on_error in (True, False):
            with self.assertRaises(gm.GrainmatError) as cm:
                m.update_batch([p, p], np.zeros((2, 3)), raise_on_error=raise_on_error)
            self.assertNotEqual(cm.exception.status, gm.OK)
            self.assertTrue(cm.exception.message)
            self.assertEqual(cm.exception.message, gm.last_error())
        # state untouched: the points still update from their committed state
        self.assertEqual(p.stress().tobytes(), s0.tobytes())
        s, _, _ = q.update([1e-4, 0, 0])
        s2, _, _, each = m.update_batch([p], [[1e-4, 0, 0]])
        self.assertEqual(s2[0].tobytes(), s.tobytes())
        self.assertEqual(each.tolist(), [0])

    def test_point_failure_carries_overall_status_and_message(self):
        m = gm.Model(DP)
        pts = [m.point(k) for k in range(4)]
        de = np.full((4, 3), 1e-5)
        de[2, 1] = np.inf
        res = m.update_batch(pts, de, raise_on_error=False)
        self.assertFalse(res.ok)
        self.assertEqual(res.status, gm.ERR_INVALID_INPUT)
        self.assertEqual(res.name, "GM_ERR_INVALID_INPUT")
        self.assertTrue(res.message)
        self.assertEqual(res.message, gm.last_error())
        self.assertEqual(res.each.tolist(), [0, 0, gm.ERR_INVALID_INPUT, 0])
        self.assertTrue(np.isnan(res.stress[2]).all())
        with self.assertRaises(gm.GrainmatError) as cm:
            res.raise_if_failed()
        self.assertEqual(cm.exception.status, gm.ERR_INVALID_INPUT)
        ok = m.update_batch(pts, np.full((4, 3), 1e-5), raise_on_error=False)
        self.assertTrue(ok.ok)
        self.assertEqual(ok.message, "")
        m.revert_batch(pts)

    def test_unknown_status_still_raises_with_code_and_message(self):
        e = gm.GrainmatError(4242, "from a newer library")
        self.assertEqual(e.status, 4242)
        self.assertEqual(e.name, "GM_STATUS_4242")
        self.assertIn("4242", str(e))
        self.assertIn("from a newer library", str(e))
        # every known code has one name, from the one table (or the library's gm_status_name)
        for code, name in gm.STATUS_NAMES.items():
            self.assertEqual(gm.status_name(code), name)
        with self.assertRaises(gm.GrainmatError) as cm:
            gm._check(4242)
        self.assertEqual(cm.exception.status, 4242)
