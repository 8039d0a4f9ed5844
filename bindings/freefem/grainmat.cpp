// grainmat.cpp -- FreeFEM plugin over grainmat's C ABI (include/grainmat.h).
//
// `load "grainmat"` in a FreeFEM script gives DEM-backed (or closed-form) material points:
//
//   int m = gmModelFile("material.toml");          // or gmModel(sceneText)
//   int[int] ids = 0:n-1;
//   int P = gmPoints(m, ids);                        // one material point per id
//   real r = gmUpdate(P, exx[], eyy[], gxy[], sxx[], syy[], sxy[], T);   // r: min step ratio
//   gmCommit(P);  gmRevert(P);  gmSave(P, "pts.bin");  int Q = gmLoad(m, "pts.bin");
//
// The plugin only forwards to the C ABI: no law, no state of its own besides the handle tables.
// Conventions are the ABI's: SI units, tension positive, Voigt (xx, yy, xy) with engineering
// shear gxy = 2 eps_xy; gmUpdate takes the TOTAL strain increment since the last commit.
// Arrays are FreeFEM's real[int] (one entry per point, e.g. the dof arrays of an FEQF field) and
// the tangent is a real[int,int] T(9, n) with T(3*i + j, k) = d sigma_i / d eps_j of point k.
//
// Errors: every gm_status other than GM_OK becomes a FreeFEM ExecError whose text carries the
// status name and gm_last_error's message (catchable with try/catch in a script; then
// gmLastStatus() / gmLastError() give the status code and the message). A failing batch call
// writes no output array and reverts the whole batch, so no point state changes (committed
// state untouched, no pending trial).
//
// Handles: models and point sets are integers (1, 2, ...) into tables owned by the plugin.
// gmModelFree / gmPointsFree release them; whatever is left is released when FreeFEM ends
// (ff_atend) or the plugin is unloaded.

#include "ff++.hpp"
#include "AFunction_ext.hpp"

#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

extern "C" {
#include "grainmat.h"
}

using namespace std;

namespace {

struct PointSet {
  vector<gm_point *> pts;
  const gm_model *model = nullptr;  // borrowed for the state names only (may be freed first)
  long model_handle = 0;
  vector<double> ratio;             // step ratios of the last successful gmUpdate
};

struct Tables {
  vector<gm_model *> models;   // index = handle - 1; nullptr once freed
  vector<PointSet *> sets;     // likewise
  void release() {
    for (auto *&s : sets) {
      if (s) {
        for (auto *p : s->pts) gm_point_free(p);
        delete s;
        s = nullptr;
      }
    }
    for (auto *&m : models) {
      gm_model_free(m);
      m = nullptr;
    }
    sets.clear();
    models.clear();
  }
  ~Tables() { release(); }
};

Tables tables;
long last_status = 0;
string last_message;

const char *status_name(gm_status s) {
  switch (s) {
    case GM_OK: return "GM_OK";
    case GM_ERR_NULL_ARGUMENT: return "GM_ERR_NULL_ARGUMENT";
    case GM_ERR_INVALID_SCENE: return "GM_ERR_INVALID_SCENE";
    case GM_ERR_INVALID_INPUT: return "GM_ERR_INVALID_INPUT";
    case GM_ERR_RVE_FAILURE: return "GM_ERR_RVE_FAILURE";
    case GM_ERR_BUFFER_TOO_SMALL: return "GM_ERR_BUFFER_TOO_SMALL";
    case GM_ERR_VERSION_MISMATCH: return "GM_ERR_VERSION_MISMATCH";
    case GM_ERR_CORRUPT_DATA: return "GM_ERR_CORRUPT_DATA";
    case GM_ERR_INVALID_STATE: return "GM_ERR_INVALID_STATE";
    case GM_ERR_IO: return "GM_ERR_IO";
    case GM_ERR_INTERNAL: return "GM_ERR_INTERNAL";
    default: return "unknown gm_status";
  }
}

string grainmat_message() {
  size_t need = gm_last_error(nullptr, 0);
  if (need <= 1) return string();
  vector<char> buf(need);
  gm_last_error(buf.data(), buf.size());
  return string(buf.data());
}

// A usage error of the plugin itself (bad handle, wrong array size, unreadable file): status -1.
[[noreturn]] void usage_error(const string &msg) {
  last_status = -1;
  last_message = msg;
  ExecError("grainmat: " + msg);
  throw;  // not reached (ExecError throws)
}

// A gm_status other than GM_OK: a FreeFEM error carrying grainmat's own message.
[[noreturn]] void gm_error(const char *call, gm_status st) {
  last_status = (long)st;
  last_message = grainmat_message();
  ExecError(string("grainmat: ") + call + " failed with " + status_name(st) + ": " + last_message);
  throw;  // not reached
}

void check(const char *call, gm_status st) {
  if (st != GM_OK) gm_error(call, st);
}

void check_abi() {
  if (gm_abi_version() != GM_ABI_VERSION) {
    ostringstream s;
    s << "ABI version mismatch: the plugin was built against grainmat.h " << GM_ABI_VERSION
      << ", the loaded libgrainmat reports " << gm_abi_version() << " (rebuild the plugin)";
    usage_error(s.str());
  }
}

gm_model *model_of(long h) {
  if (h < 1 || h > (long)tables.models.size() || !tables.models[h - 1]) {
    ostringstream s;
    s << "no model with handle " << h << " (never created or already freed)";
    usage_error(s.str());
  }
  return tables.models[h - 1];
}

PointSet *set_of(long h) {
  if (h < 1 || h > (long)tables.sets.size() || !tables.sets[h - 1]) {
    ostringstream s;
    s << "no point set with handle " << h << " (never created or already freed)";
    usage_error(s.str());
  }
  return tables.sets[h - 1];
}

long add_model(gm_model *m) {
  tables.models.push_back(m);
  return (long)tables.models.size();
}

long add_set(PointSet *s) {
  tables.sets.push_back(s);
  return (long)tables.sets.size();
}

void need_size(const char *what, long have, long want) {
  if (have != want) {
    ostringstream s;
    s << what << " has " << have << " entries, the point set " << want;
    usage_error(s.str());
  }
}

void out_size(KN<double> *a, long n) {
  if (a->N() != n) a->resize(n);
}

vector<string> names_of(const gm_model *m) {
  size_t need = 0;
  check("gm_state_names", gm_state_names(m, nullptr, 0, &need));
  vector<char> buf(need + 1, '\0');
  size_t w = 0;
  check("gm_state_names", gm_state_names(m, buf.data(), buf.size(), &w));
  vector<string> out;
  string cur;
  for (const char *c = buf.data(); *c; ++c) {
    if (*c == '\n') {
      out.push_back(cur);
      cur.clear();
    } else {
      cur += *c;
    }
  }
  if (!cur.empty()) out.push_back(cur);
  return out;
}

// ---------------------------------------------------------------- versions

long ff_abi_version() { return (long)gm_abi_version(); }
long ff_header_abi_version() { return (long)GM_ABI_VERSION; }
string ff_version() { return gm_version_string(); }

// ---------------------------------------------------------------- models

long ff_model(string *const &scene) {
  check_abi();
  gm_model *m = nullptr;
  check("gm_model_new", gm_model_new(scene->c_str(), &m));
  return add_model(m);
}

long ff_model_file(string *const &path) {
  check_abi();
  ifstream f(path->c_str(), ios::binary);
  if (!f) usage_error("cannot read the scene file '" + *path + "'");
  ostringstream text;
  text << f.rdbuf();
  gm_model *m = nullptr;
  check("gm_model_new", gm_model_new(text.str().c_str(), &m));
  return add_model(m);
}

long ff_model_free(const long &h) {
  gm_model *m = model_of(h);
  for (auto *s : tables.sets)
    if (s && s->model == m) s->model = nullptr;  // the points stay valid (ABI rule)
  gm_model_free(m);
  tables.models[h - 1] = nullptr;
  return 0;
}

string *ff_law(Stack s, const long &h) {
  const char *law = gm_model_law(model_of(h));
  return Add2StackOfPtr2Free(s, new string(law ? law : ""));
}

long ff_state_count(const long &h) {
  size_t c = 0;
  check("gm_model_state_count", gm_model_state_count(model_of(h), &c));
  return (long)c;
}

string *ff_state_names(Stack s, const long &h) {
  vector<string> names = names_of(model_of(h));
  string all;
  for (size_t i = 0; i < names.size(); ++i) all += (i ? "\n" : "") + names[i];
  return Add2StackOfPtr2Free(s, new string(all));
}

// The scene's warnings (gm_model_warnings), one per line; "" when there are none.
string *ff_warnings(Stack s, const long &h) {
  const gm_model *m = model_of(h);
  size_t need = 0;
  check("gm_model_warnings", gm_model_warnings(m, nullptr, 0, &need));
  vector<char> buf(need + 1, '\0');
  size_t w = 0;
  check("gm_model_warnings", gm_model_warnings(m, buf.data(), buf.size(), &w));
  return Add2StackOfPtr2Free(s, new string(buf.data()));
}

// Index of a state variable by name, -1 if the law has none of that name.
long ff_state_index(const long &h, string *const &name) {
  vector<string> names = names_of(model_of(h));
  for (size_t i = 0; i < names.size(); ++i)
    if (names[i] == *name) return (long)i;
  return -1;
}

// ---------------------------------------------------------------- points

long ff_points(const long &mh, KN<long> *const &ids) {
  gm_model *m = model_of(mh);
  auto *s = new PointSet;
  s->model = m;
  s->model_handle = mh;
  for (long k = 0; k < ids->N(); ++k) {
    long id = (*ids)[k];
    gm_point *p = nullptr;
    gm_status st = id < 0 ? GM_ERR_INVALID_INPUT : gm_init_point(m, (uint64_t)id, &p);
    if (st != GM_OK) {
      for (auto *q : s->pts) gm_point_free(q);
      delete s;
      if (id < 0) usage_error("point ids must be >= 0");
      gm_error("gm_init_point", st);
    }
    s->pts.push_back(p);
  }
  return add_set(s);
}

long ff_points_free(const long &h) {
  PointSet *s = set_of(h);
  for (auto *p : s->pts) gm_point_free(p);
  delete s;
  tables.sets[h - 1] = nullptr;
  return 0;
}

long ff_npoints(const long &h) { return (long)set_of(h)->pts.size(); }

// gmUpdate(P, exx, eyy, gxy, sxx, syy, sxy, T): one gm_update_batch call for all points.
// Returns the smallest step ratio (gmStepRatios gives each point's). On error nothing is written
// and the batch is reverted.
double ff_update(const long &h, KN<double> *const &exx, KN<double> *const &eyy,
                 KN<double> *const &gxy, KN<double> *const &sxx, KN<double> *const &syy,
                 KN<double> *const &sxy, KNM<double> *const &T) {
  PointSet *s = set_of(h);
  long n = (long)s->pts.size();
  need_size("exx", exx->N(), n);
  need_size("eyy", eyy->N(), n);
  need_size("gxy", gxy->N(), n);
  if (n == 0) return 1.0;  // an empty set: nothing to update
  vector<double> de(3 * n), st(3 * n), tg(9 * n), r(n);
  vector<gm_status> each(n);
  for (long k = 0; k < n; ++k) {
    de[3 * k] = (*exx)[k];
    de[3 * k + 1] = (*eyy)[k];
    de[3 * k + 2] = (*gxy)[k];
  }
  gm_status status =
      gm_update_batch(s->pts.data(), n, de.data(), st.data(), tg.data(), r.data(), each.data());
  if (status != GM_OK) {
    last_message = grainmat_message();  // keep it: the revert below may not touch it, but be safe
    string msg = last_message;
    long first = -1;
    for (long k = 0; k < n; ++k)
      if (each[k] != GM_OK) {
        first = k;
        break;
      }
    gm_revert_batch(s->pts.data(), n);
    last_status = (long)status;
    last_message = msg;
    ostringstream m;
    m << "grainmat: gm_update_batch failed with " << status_name(status);
    if (first >= 0) m << " at point " << first;
    m << ": " << msg << " (batch reverted, no point state changed)";
    ExecError(m.str());
  }
  out_size(sxx, n);
  out_size(syy, n);
  out_size(sxy, n);
  if (T->N() != 9 || T->M() != n) T->resize(9, n);
  double rmin = 1.0;
  for (long k = 0; k < n; ++k) {
    (*sxx)[k] = st[3 * k];
    (*syy)[k] = st[3 * k + 1];
    (*sxy)[k] = st[3 * k + 2];
    for (long c = 0; c < 9; ++c) (*T)(c, k) = tg[9 * k + c];
    if (r[k] < rmin) rmin = r[k];
  }
  s->ratio = r;
  return rmin;
}

// Step ratios of the last successful gmUpdate of the set (1 where no update was made yet).
long ff_step_ratios(const long &h, KN<double> *const &ratio) {
  PointSet *s = set_of(h);
  long n = (long)s->pts.size();
  out_size(ratio, n);
  for (long k = 0; k < n; ++k) (*ratio)[k] = s->ratio.empty() ? 1.0 : s->ratio[k];
  return n;
}

long ff_commit(const long &h) {
  PointSet *s = set_of(h);
  if (s->pts.empty()) return 0;
  check("gm_commit_batch", gm_commit_batch(s->pts.data(), s->pts.size()));
  return 0;
}

long ff_revert(const long &h) {
  PointSet *s = set_of(h);
  if (s->pts.empty()) return 0;
  check("gm_revert_batch", gm_revert_batch(s->pts.data(), s->pts.size()));
  return 0;
}

// Latest stress (trial if pending, else committed) of every point.
long ff_stress(const long &h, KN<double> *const &sxx, KN<double> *const &syy,
               KN<double> *const &sxy) {
  PointSet *s = set_of(h);
  long n = (long)s->pts.size();
  vector<double> st(3 * n);
  for (long k = 0; k < n; ++k) check("gm_stress", gm_stress(s->pts[k], &st[3 * k]));
  out_size(sxx, n);
  out_size(syy, n);
  out_size(sxy, n);
  for (long k = 0; k < n; ++k) {
    (*sxx)[k] = st[3 * k];
    (*syy)[k] = st[3 * k + 1];
    (*sxy)[k] = st[3 * k + 2];
  }
  return n;
}

vector<double> state_of(gm_point *p) {
  size_t need = 0;
  check("gm_state", gm_state(p, nullptr, 0, &need));
  vector<double> v(need);
  size_t w = 0;
  if (need) check("gm_state", gm_state(p, v.data(), v.size(), &w));
  return v;
}

// All state variables: S(i, k) = variable i (gm_state_names order) of point k.
long ff_state(const long &h, KNM<double> *const &S) {
  PointSet *s = set_of(h);
  long n = (long)s->pts.size();
  vector<vector<double>> all(n);
  long m = 0;
  for (long k = 0; k < n; ++k) {
    all[k] = state_of(s->pts[k]);
    m = (long)all[k].size();
  }
  if (S->N() != m || S->M() != n) S->resize(m, n);
  for (long k = 0; k < n; ++k)
    for (long i = 0; i < m; ++i) (*S)(i, k) = all[k][(size_t)i];
  return m;
}

// One state variable by name for every point (an unknown name is an error).
long ff_state_var(const long &h, string *const &name, KN<double> *const &v) {
  PointSet *s = set_of(h);
  long n = (long)s->pts.size();
  const gm_model *m = s->model;
  if (!m) {
    // the model was freed: any model of the same law would do, but we cannot know it
    usage_error("gmStateVar: the point set's model was freed (use gmState)");
  }
  vector<string> names = names_of(m);
  long idx = -1;
  for (size_t i = 0; i < names.size(); ++i)
    if (names[i] == *name) idx = (long)i;
  if (idx < 0) {
    string all;
    for (auto &x : names) all += " " + x;
    usage_error("no state variable '" + *name + "' (the law has:" + all + ")");
  }
  vector<double> out(n);
  for (long k = 0; k < n; ++k) out[k] = state_of(s->pts[k])[idx];
  out_size(v, n);
  for (long k = 0; k < n; ++k) (*v)[k] = out[k];
  return n;
}

// ---------------------------------------------------------------- save / load
// File: "GMFFPTS1", u64 n, then per point u64 length + the gm_point_save buffer.

const char MAGIC[8] = {'G', 'M', 'F', 'F', 'P', 'T', 'S', '1'};

long ff_save(const long &h, string *const &path) {
  PointSet *s = set_of(h);
  string data(MAGIC, 8);
  auto put64 = [&](uint64_t x) {
    for (int b = 0; b < 8; ++b) data += (char)((x >> (8 * b)) & 0xff);
  };
  put64(s->pts.size());
  for (auto *p : s->pts) {
    size_t need = 0;
    check("gm_point_save", gm_point_save(p, nullptr, 0, &need));
    vector<uint8_t> buf(need);
    size_t w = 0;
    check("gm_point_save", gm_point_save(p, buf.data(), buf.size(), &w));
    put64(w);
    data.append((const char *)buf.data(), w);
  }
  string tmp = *path + ".tmp~";
  {
    ofstream f(tmp.c_str(), ios::binary | ios::trunc);
    if (!f) usage_error("cannot write '" + tmp + "'");
    f.write(data.data(), (streamsize)data.size());
    if (!f) usage_error("cannot write '" + tmp + "'");
  }
  if (rename(tmp.c_str(), path->c_str()) != 0) usage_error("cannot rename '" + tmp + "'");
  return (long)s->pts.size();
}

long ff_load(const long &mh, string *const &path) {
  gm_model *m = model_of(mh);
  ifstream f(path->c_str(), ios::binary);
  if (!f) usage_error("cannot read '" + *path + "'");
  ostringstream ss;
  ss << f.rdbuf();
  string data = ss.str();
  size_t pos = 0;
  auto get64 = [&](uint64_t &x) -> bool {
    if (data.size() - pos < 8) return false;
    x = 0;
    for (int b = 0; b < 8; ++b) x |= (uint64_t)(uint8_t)data[pos + b] << (8 * b);
    pos += 8;
    return true;
  };
  uint64_t n = 0;
  if (data.size() < 8 || memcmp(data.data(), MAGIC, 8) != 0)
    usage_error("'" + *path + "' is not a gmSave file (bad magic)");
  pos = 8;
  if (!get64(n) || n > data.size()) usage_error("'" + *path + "' is truncated (header)");
  auto *s = new PointSet;
  s->model = m;
  s->model_handle = mh;
  for (uint64_t k = 0; k < n; ++k) {
    uint64_t len = 0;
    if (!get64(len) || len > data.size() - pos) {
      for (auto *q : s->pts) gm_point_free(q);
      delete s;
      usage_error("'" + *path + "' is truncated (point " + to_string(k) + ")");
    }
    gm_point *p = nullptr;
    gm_status st = gm_point_load(m, (const uint8_t *)data.data() + pos, len, &p);
    if (st != GM_OK) {
      for (auto *q : s->pts) gm_point_free(q);
      delete s;
      gm_error("gm_point_load", st);
    }
    pos += len;
    s->pts.push_back(p);
  }
  if (pos != data.size()) {
    for (auto *q : s->pts) gm_point_free(q);
    delete s;
    usage_error("'" + *path + "' has trailing bytes");
  }
  return add_set(s);
}

// ---------------------------------------------------------------- errors

long ff_last_status() { return last_status; }
string ff_last_error() { return last_message; }

// A zero-argument script function returning a string (FreeFEM strings are string* owned by the
// evaluation stack).
class StringOp0 : public OneOperator {
  typedef string (*func)();
  func f;
  class Code : public E_F0 {
    func f;
   public:
    explicit Code(func ff) : f(ff) {}
    AnyType operator()(Stack s) const {
      return SetAny<string *>(Add2StackOfPtr2Free(s, new string(f())));
    }
  };
 public:
  explicit StringOp0(func ff) : OneOperator(atype<string *>()), f(ff) {}
  E_F0 *code(const basicAC_F0 &) const { return new Code(f); }
};

void release_all() { tables.release(); }

}  // namespace

static void init() {
  Global.Add("gmAbiVersion", "(", new OneOperator0<long>(ff_abi_version));
  Global.Add("gmHeaderAbiVersion", "(", new OneOperator0<long>(ff_header_abi_version));
  Global.Add("gmVersion", "(", new StringOp0(ff_version));
  Global.Add("gmModel", "(", new OneOperator1_<long, string *>(ff_model));
  Global.Add("gmModelFile", "(", new OneOperator1_<long, string *>(ff_model_file));
  Global.Add("gmModelFree", "(", new OneOperator1_<long, long>(ff_model_free));
  Global.Add("gmLaw", "(", new OneOperator1s_<string *, long>(ff_law));
  Global.Add("gmStateCount", "(", new OneOperator1_<long, long>(ff_state_count));
  Global.Add("gmStateNames", "(", new OneOperator1s_<string *, long>(ff_state_names));
  Global.Add("gmWarnings", "(", new OneOperator1s_<string *, long>(ff_warnings));
  Global.Add("gmStateIndex", "(", new OneOperator2_<long, long, string *>(ff_state_index));
  Global.Add("gmPoints", "(", new OneOperator2_<long, long, KN<long> *>(ff_points));
  Global.Add("gmPointsFree", "(", new OneOperator1_<long, long>(ff_points_free));
  Global.Add("gmNPoints", "(", new OneOperator1_<long, long>(ff_npoints));
  Global.Add("gmUpdate", "(",
             new OneOperator8_<double, long, KN<double> *, KN<double> *, KN<double> *,
                               KN<double> *, KN<double> *, KN<double> *, KNM<double> *>(
                 ff_update));
  Global.Add("gmStepRatios", "(", new OneOperator2_<long, long, KN<double> *>(ff_step_ratios));
  Global.Add("gmCommit", "(", new OneOperator1_<long, long>(ff_commit));
  Global.Add("gmRevert", "(", new OneOperator1_<long, long>(ff_revert));
  Global.Add("gmStress", "(",
             new OneOperator4_<long, long, KN<double> *, KN<double> *, KN<double> *>(ff_stress));
  Global.Add("gmState", "(", new OneOperator2_<long, long, KNM<double> *>(ff_state));
  Global.Add("gmStateVar", "(",
             new OneOperator3_<long, long, string *, KN<double> *>(ff_state_var));
  Global.Add("gmSave", "(", new OneOperator2_<long, long, string *>(ff_save));
  Global.Add("gmLoad", "(", new OneOperator2_<long, long, string *>(ff_load));
  Global.Add("gmLastStatus", "(", new OneOperator0<long>(ff_last_status));
  Global.Add("gmLastError", "(", new StringOp0(ff_last_error));
  ff_atend(release_all);
}

LOADFUNC(init)
