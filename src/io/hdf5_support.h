#pragma once
/// @file
/// Layer 8 (io), internal: the HDF5 helpers the run-file writer and reader share. Every value
/// read from a file is checked for rank, shape, class and size before a byte is read, so that no
/// file can make a read overrun its buffer or allocate without bound (docs/reliability.md).
/// Only src/io includes it; nothing here is part of atc's interface.

#include <signal.h>

#include <string>
#include <vector>

#include <hdf5.h>

#include "atc/experiment/memory.h"
#include "atc/io/hdf5_file.h"

namespace atc::io::detail {

/// Owns one HDF5 identifier and closes it with the right function.
/// Owns one HDF5 identifier and closes it with the right function.
class Handle {
 public:
  Handle() = default;
  Handle(hid_t id, herr_t (*close)(hid_t), const std::string& what) : id_(id), close_(close) {
    if (id_ < 0) throw FileError("HDF5: " + what + " failed");
  }
  Handle(Handle&& o) noexcept : id_(o.id_), close_(o.close_) { o.id_ = -1; }
  Handle& operator=(Handle&& o) noexcept {
    std::swap(id_, o.id_);
    std::swap(close_, o.close_);
    return *this;
  }
  ~Handle() { Close(); }
  void Close() {
    if (id_ >= 0 && close_) close_(id_);
    id_ = -1;
  }
  hid_t get() const { return id_; }

 private:
  hid_t id_ = -1;
  herr_t (*close_)(hid_t) = nullptr;
};

void Check(herr_t status, const std::string& what);
/// Writing an output: a failure is the machine's (disk full, I/O error), not the input's.
void CheckWrite(herr_t status, const std::string& what);
/// HDF5 prints its error stack to stderr by default; this library reports errors itself. The
/// setting is per thread in Debian's thread-safe HDF5, so every thread that calls HDF5 runs
/// this. HDF5's own atexit clean-up is turned off: after a failed write (disk full) it would
/// close the half-written file at exit and crash there.
void SilenceHdf5();
Handle StringType(size_t fixed = 0);
void WriteStringAttribute(hid_t obj, const char* name, const std::string& value);
void WriteIntAttribute(hid_t obj, const char* name, long value);
/// A transfer property list with a small type-conversion buffer, for writing variable-length
/// strings: HDF5's default allocates and zeroes 1 MiB of conversion and background buffer for
/// every such write (in perf, 0.4 ms of the 1.2 ms it took to create a run file).
Handle SmallConversionBuffer();
void WriteStringDataset(hid_t loc, const char* name, const std::string& value);
/// Writes v as a contiguous 1-D float64 dataset. It is written whole right after creation, so
/// HDF5's fill pass (which would write the dataset twice) is turned off.
void WriteDoubles(hid_t loc, const char* name, const std::vector<double>& v);
/// Writes `names` as a 1-D dataset of variable-length strings.
void WriteNames(hid_t loc, const char* name, const std::vector<std::string>& names);
/// Writes `names` as a 1-D attribute of variable-length strings.
void WriteNamesAttribute(hid_t obj, const char* name, const std::vector<std::string>& names);
void WriteDoubleAttribute(hid_t obj, const char* name, double value);
/// The memory type of RunRow for reading or writing /runs of a file of that schema version. In
/// atc.run/1 the claimed rate's maximum was called max_Vdot and max_V_rate did not exist.
Handle RunRowType(int version = kSchemaVersion);
/// atc.run/1 kept yih_wu_2020's figures as columns of /runs; these are their names, the same as
/// the law's kFigures.
const std::vector<std::string>& V1Figures();
/// A compound of those columns, as doubles one after the other.
Handle V1FigureType();
/// The blocks and channels of an atc.run/1 file (its /trajectories held both; Vdot was the
/// claimed rate). Offsets are those of a SampleLog row.
void V1Layout(std::vector<closed_loop::Slice>* blocks, std::vector<closed_loop::Slice>* channels,
              std::vector<std::string>* channel_datasets);
std::string UtcNow();
void CopyString(char* dst, size_t n, const std::string& src);
/// Whether `path` exists in the file. Every link along it must be a hard link: a soft link, an
/// external link (another file) or a user-defined one in an input is refused, never followed.
bool Exists(hid_t loc, const char* path);
/// Opens a dataset whose path Exists() checked, refusing data stored outside the file: external
/// storage (raw data in other files) and virtual datasets (views of other datasets or files).
hid_t OpenStoredDataset(hid_t loc, const std::string& name, hid_t dapl = H5P_DEFAULT);
/// Dataset access without a chunk cache. Every chunk here is one run's row, read or written
/// whole exactly once, so caching gains nothing; HDF5's default (1 MiB per open dataset) would
/// otherwise grow with the number of files a merge keeps open.
Handle NoChunkCache();
/// File access with a small, bounded metadata cache. HDF5's default lets each open file's cache
/// grow to 32 MiB as chunk-index nodes are visited: a merge reading every run of 15 batch files
/// grew by 10 KB per run merged (31 -> 74 MB resident from 600 to 4800 runs). Every object here
/// is visited once, in order, so a small cache loses nothing.
Handle SmallMetadataCache();
// ---- checked reading: every value read from a file is checked for rank, shape, class and size
// before a byte is read, so that no file can make a read overrun its buffer or allocate without
// bound. The limits are those of docs/reliability.md (the budget of a file).
constexpr size_t kMaxStringBytes = 1 << 20;  ///< an attribute or /config: at most 1 MiB of text

/// "attribute 'kind'" or "dataset '/config'", for messages.
std::string ObjectName(bool attribute, const std::string& name);
/// The dataspace of an attribute or dataset must be scalar (one value, rank 0).
void RequireScalar(hid_t obj, bool attribute, const std::string& what);
std::string ClassName(H5T_class_t c);
/// One string (scalar dataspace, class string, fixed or variable length, at most
/// kMaxStringBytes) from an attribute or a dataset.
/// For an attribute, parent and name are its object and name (to find its stored form).
std::string ReadStringValue(hid_t obj, bool attribute, const std::string& what, hid_t parent = -1,
                            const char* name = nullptr);
std::string ReadStringAttribute(hid_t obj, const char* name, const std::string& fallback);
/// One integer (scalar dataspace, class integer, at most 8 bytes).
long long ReadIntAttribute(hid_t obj, const char* name, long long fallback);
void WriteLongLongAttribute(hid_t obj, const char* name, long long value);
std::vector<hsize_t> Dims(hid_t ds);
/// The values of dataset `name` must be floating-point numbers (an integer-typed or string
/// dataset is refused, not converted).
void RequireFloat(hid_t ds, const std::string& name);
/// The budget of a file (docs/reliability.md): /time holds at most kMaxSamples values (the
/// configuration's own limit, output.rate_hz * solver.t_final <= 1e7, plus one), and no dataset
/// declares more data than its stored bytes can hold. Both are checked before anything is
/// allocated: a 124 KB file declaring a chunked /time of 2e8 values, never written, made analyze
/// and merge allocate 1.6 GB before refusing it.
constexpr hsize_t kMaxSamples = 10000001;

/// How many times its stored bytes a deflated dataset may declare. Deflate itself packs at most
/// about 1032:1 (kMaxCompression, with headroom: any other filtered dataset). What atc writes
/// needs less (docs/reliability-io.md "Compression ratios", measured over paper runs, sweeps with
/// output.compress and summary sweeps): the trajectories up to 216:1 (a run that stopped at t = 0
/// is NaN padding; a set point's x_d is constant), /runs up to 30:1 (every run refused with the
/// same message); /figures/values and /sweep/draws are not deflated (up to 3.3:1 in files of
/// earlier releases, chunked by row). The bounds are about twice those, and a file whose data
/// declare more is refused before anything of it is read.
constexpr double kMaxCompression = 1100.0;
constexpr double kMaxTrajectoryCompression = 400.0;
constexpr double kMaxTableCompression = 64.0;

/// Refuses a dataset that declares more values than its stored bytes can hold: all of them if it
/// is not filtered, `max_ratio` times them if it is (compressed).
void RequireStored(hid_t ds, const std::string& name, double max_ratio = kMaxCompression);
/// Every string field of a row read from a file ends with a NUL (a fixed-length field that
/// the file fills completely has none).
void Terminate(RunRow& row);
/// Reads the whole float64 dataset `name`.
std::vector<double> ReadAllDoubles(hid_t loc, const std::string& name, std::vector<hsize_t>* dims = nullptr);
/// Rows read at once by ReadRowBlocks. libhdf5 keeps a map entry (two dataspaces, ~2 KB) per chunk
/// a read touches: read whole, a table chunked by row (/figures/values and /sweep/draws of files
/// before 2026-12) cost 4.4 KB per run and 0.2 ms per run (453 MB and 19 s for 100,000 runs).
constexpr hsize_t kRowBlock = static_cast<hsize_t>(experiment::kRowsPerBlock);
/// Reads rows [0, rows) of the dataset ds (of shape (rows, ...), `row_bytes` bytes per row in
/// memory type `type`) into `out`, kRowBlock rows per H5Dread.
void ReadRowBlocks(hid_t ds, hid_t type, size_t row_bytes, hsize_t rows, void* out, const std::string& what);
/// Selects row `r` of a dataset of shape (R, ...) and returns the memory space of one row.
Handle SelectRow(hid_t filespace, const std::vector<hsize_t>& dims, hsize_t r);
/// Runs while a file's metadata is read (see the section comment above); 0 s disables it.
class ReadDeadline {
 public:
  explicit ReadDeadline(const std::string& path);
  ~ReadDeadline();
  void Pause();
  void Resume();
  ReadDeadline(const ReadDeadline&) = delete;
  ReadDeadline& operator=(const ReadDeadline&) = delete;

 private:
  unsigned seconds_;
  struct sigaction old_ {};
};

/// Reads the attribute `names` of a group: a 1-D string attribute of at most `max` entries.
std::vector<std::string> ReadNamesAttribute(hid_t obj, const std::string& where, size_t max = 64);
/// Reads a 1-D dataset of variable-length strings of at most `max` entries.
std::vector<std::string> ReadNames(hid_t loc, const std::string& name, size_t max = 100000);

/// SetReadDeadlineSeconds's setting.
void SetDeadline(unsigned seconds);

}  // namespace atc::io::detail
