#include "global_heap.h"

#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <map>
#include <utility>
#include <vector>

#include "atc/io/output_file.h"

namespace atc::io {
namespace {

// The layouts below are those of the HDF5 file format specification (version 3.0), section III.E
// "Global Heap" and the disk form of variable-length data in H5Tvlen.c: little-endian integers,
// addresses and lengths of the superblock's sizes (sizeof_addr, sizeof_size).

/// Reads n bytes at offset, or returns false (short file, I/O error).
bool ReadAt(int fd, uint64_t offset, void* buf, size_t n) {
  auto* p = static_cast<unsigned char*>(buf);
  while (n > 0) {
    const ssize_t r = ::pread(fd, p, n, static_cast<off_t>(offset));
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) return false;
    p += r;
    n -= static_cast<size_t>(r);
    offset += static_cast<uint64_t>(r);
  }
  return true;
}

uint64_t Decode(const unsigned char* p, size_t bytes) {
  uint64_t v = 0;
  for (size_t i = bytes; i-- > 0;) v = (v << 8) | p[i];
  return v;
}

struct FileLayout {
  int fd = -1;
  uint64_t size = 0;       ///< bytes in the file
  uint64_t base = 0;       ///< base address (the user block's size)
  size_t sizeof_addr = 8;  ///< bytes of an address
  size_t sizeof_size = 8;  ///< bytes of a length
};

FileLayout LayoutOf(hid_t file, const std::string& what) {
  FileLayout l;
  const hid_t fapl = H5Fget_access_plist(file);
  if (fapl < 0) throw FileError("HDF5: reading the access properties for " + what + " failed");
  const hid_t driver = H5Pget_driver(fapl);
  H5Pclose(fapl);
  if (driver != H5FD_SEC2) throw FileError(what + ": the file is not opened with the POSIX (sec2) driver");
  void* handle = nullptr;
  if (H5Fget_vfd_handle(file, H5P_DEFAULT, &handle) < 0 || handle == nullptr)
    throw FileError("HDF5: reading the file handle for " + what + " failed");
  l.fd = *static_cast<int*>(handle);
  struct stat st {};
  if (::fstat(l.fd, &st) != 0) throw FileError(what + ": cannot stat the file: " + std::strerror(errno));
  l.size = static_cast<uint64_t>(st.st_size);
  const hid_t fcpl = H5Fget_create_plist(file);
  if (fcpl < 0) throw FileError("HDF5: reading the creation properties for " + what + " failed");
  hsize_t userblock = 0;
  size_t sa = 0, ss = 0;
  const bool ok = H5Pget_userblock(fcpl, &userblock) >= 0 && H5Pget_sizes(fcpl, &sa, &ss) >= 0;
  H5Pclose(fcpl);
  if (!ok || (sa != 2 && sa != 4 && sa != 8) || (ss != 2 && ss != 4 && ss != 8))
    throw FileError(what + ": the file's address or length size is not 2, 4 or 8 bytes");
  if (userblock > l.size) throw FileError(what + ": the file's user block is larger than the file");
  l.base = userblock;
  l.sizeof_addr = sa;
  l.sizeof_size = ss;
  return l;
}

/// The objects of one global heap collection: index -> size in bytes.
using Collection = std::map<uint64_t, uint64_t>;

Collection ReadCollection(const FileLayout& l, uint64_t address, const std::string& what) {
  const std::string where = what + ": the global heap collection at address " + std::to_string(address);
  // Header: "GCOL", version 1, 3 reserved bytes, collection size (sizeof_size, header included).
  unsigned char head[16];
  const size_t head_bytes = 8 + l.sizeof_size;
  if (address > l.size || l.size - address < head_bytes || !ReadAt(l.fd, address, head, head_bytes))
    throw FileError(where + " lies outside the file (" + std::to_string(l.size) + " bytes)");
  if (std::memcmp(head, "GCOL", 4) != 0 || head[4] != 1) throw FileError(where + " is not a global heap collection");
  const uint64_t size = Decode(head + 8, l.sizeof_size);
  if (size < head_bytes || size > l.size - address)
    throw FileError(where + " declares " + std::to_string(size) + " bytes, beyond the end of the file");
  // Objects: index (2), reference count (2), reserved (4), size (sizeof_size), then the data
  // padded to a multiple of 8. The walk is libhdf5's own (H5HG__cache_heap_deserialize), so that
  // every object it will use is one checked here: index 0 is free space whose size counts its
  // header, and the walk goes on after it; a remainder too small for a header is free space.
  // libhdf5 loops forever on free space of size 0, and reads past the collection for an object
  // that does not fit: both are refused.
  Collection objects;
  const size_t object_head = 8 + l.sizeof_size;
  uint64_t at = head_bytes;
  while (at < size && size - at >= object_head) {
    unsigned char oh[16];
    if (!ReadAt(l.fd, address + at, oh, object_head)) throw FileError(where + " cannot be read");
    const uint64_t index = Decode(oh, 2);
    const uint64_t bytes = Decode(oh + 8, l.sizeof_size);
    uint64_t need = bytes;  // free space
    if (index == 0) {
      if (bytes < object_head)
        throw FileError(where + " holds free space of " + std::to_string(bytes) + " bytes, less than its own header");
    } else {
      need = bytes > UINT64_MAX - 7 - object_head ? UINT64_MAX : object_head + (bytes + 7) / 8 * 8;
      if (!objects.emplace(index, bytes).second)
        throw FileError(where + " holds object " + std::to_string(index) + " twice");
    }
    if (need > size - at)
      throw FileError(where + ": object " + std::to_string(index) + " declares " + std::to_string(bytes) +
                      " bytes, beyond the collection's end");
    at += need;
  }
  return objects;
}

/// Checks n references (4 + sizeof_addr + 4 bytes each) against the file's global heap.
void CheckReferences(const FileLayout& l, const unsigned char* refs, size_t n, size_t max_bytes, const std::string& what) {
  const size_t ref_bytes = 4 + l.sizeof_addr + 4;
  std::map<uint64_t, Collection> collections;
  for (size_t i = 0; i < n; ++i) {
    const unsigned char* r = refs + i * ref_bytes;
    const uint64_t length = Decode(r, 4);
    const uint64_t address = Decode(r + 4, l.sizeof_addr);
    const uint64_t index = Decode(r + 4 + l.sizeof_addr, 4);
    const std::string item = n == 1 ? what : what + " (string " + std::to_string(i) + ")";
    // libhdf5 reads the heap object whenever the address is not 0, whatever the length (a length
    // of 0 pointing at the free space, object 0, made it copy the free space into a 4 KB buffer).
    if (address == 0) continue;  // no heap object: an empty or null string, nothing is read
    if (length > max_bytes)
      throw FileError(item + " declares a string of " + std::to_string(length) + " bytes, at most " +
                      std::to_string(max_bytes));
    if (address > l.size - l.base) throw FileError(item + " refers to a heap outside the file");
    auto c = collections.find(address);
    if (c == collections.end()) c = collections.emplace(address, ReadCollection(l, l.base + address, item)).first;
    const auto o = index == 0 ? c->second.end() : c->second.find(index);  // 0 is the free space
    if (o == c->second.end())
      throw FileError(item + " refers to object " + std::to_string(index) +
                      (index == 0 ? " (the free space)" : ", which its global heap collection does not hold"));
    if (o->second != length)
      throw FileError(item + " declares " + std::to_string(length) + " bytes but its heap object holds " +
                      std::to_string(o->second));
  }
}

// ---- object headers (format specification IV.A), to find an attribute message's data

constexpr unsigned kDatatypeMessage = 0x03;
constexpr unsigned kContinuationMessage = 0x10;
constexpr unsigned kAttributeMessage = 0x0C;
constexpr unsigned kAttributeInfoMessage = 0x15;
constexpr size_t kMaxHeaderChunks = 256;
constexpr uint64_t kMaxHeaderBytes = 16u << 20;

struct HeaderMessage {
  unsigned type = 0;
  unsigned flags = 0;
  std::vector<unsigned char> data;
};

/// Every message of the object header at (relative) address addr, continuation blocks included.
std::vector<HeaderMessage> ReadHeaderMessages(const FileLayout& l, uint64_t addr, const std::string& what) {
  const std::string where = what + ": the object header at address " + std::to_string(addr);
  auto read = [&](uint64_t at, uint64_t n) {
    if (at > l.size || n > l.size - at || n > kMaxHeaderBytes) throw FileError(where + " lies outside the file");
    std::vector<unsigned char> b(static_cast<size_t>(n));
    if (n > 0 && !ReadAt(l.fd, at, b.data(), b.size())) throw FileError(where + " cannot be read");
    return b;
  };
  if (addr > l.size - l.base) throw FileError(where + " lies outside the file");
  const uint64_t start = l.base + addr;
  const std::vector<unsigned char> sig = read(start, 4);
  const bool v2 = std::memcmp(sig.data(), "OHDR", 4) == 0;
  std::vector<std::pair<uint64_t, uint64_t>> chunks;  // (absolute address of the messages, bytes)
  bool creation_order = false;
  if (v2) {
    const std::vector<unsigned char> p = read(start, 6);
    if (p[4] != 2) throw FileError(where + " has an unknown version");
    const unsigned flags = p[5];
    creation_order = (flags & 0x04) != 0;
    uint64_t at = start + 6 + ((flags & 0x20) ? 16 : 0) + ((flags & 0x10) ? 4 : 0);
    const size_t size_bytes = size_t{1} << (flags & 0x03);
    const std::vector<unsigned char> sz = read(at, size_bytes);
    at += size_bytes;
    chunks.emplace_back(at, Decode(sz.data(), size_bytes));
  } else {
    const std::vector<unsigned char> p = read(start, 16);
    if (p[0] != 1) throw FileError(where + " is not an object header");
    chunks.emplace_back(start + 16, Decode(p.data() + 8, 4));
  }
  std::vector<HeaderMessage> out;
  for (size_t c = 0; c < chunks.size(); ++c) {
    if (c >= kMaxHeaderChunks) throw FileError(where + " has more than " + std::to_string(kMaxHeaderChunks) + " blocks");
    const std::vector<unsigned char> b = read(chunks[c].first, chunks[c].second);
    size_t at = 0;
    if (v2 && c > 0) {
      if (b.size() < 4 || std::memcmp(b.data(), "OCHK", 4) != 0) throw FileError(where + " has a damaged continuation block");
      at = 4;
    }
    // A v2 continuation block ends in a checksum (chunk 0's size excludes its own).
    const size_t end = v2 && c > 0 ? b.size() - 4 : b.size();
    const size_t head = v2 ? 4 + (creation_order ? 2 : 0) : 8;
    while (end - at >= head && end > at) {
      HeaderMessage m;
      size_t size = 0;
      if (v2) {
        m.type = b[at];
        size = static_cast<size_t>(Decode(&b[at + 1], 2));
        m.flags = b[at + 3];
      } else {
        m.type = static_cast<unsigned>(Decode(&b[at], 2));
        size = static_cast<size_t>(Decode(&b[at + 2], 2));
        m.flags = b[at + 4];
      }
      at += head;
      if (size > end - at) throw FileError(where + " has a message longer than its block");
      m.data.assign(b.begin() + static_cast<std::ptrdiff_t>(at), b.begin() + static_cast<std::ptrdiff_t>(at + size));
      at += size;
      if (m.type == kContinuationMessage) {
        if (m.data.size() < l.sizeof_addr + l.sizeof_size) throw FileError(where + " has a damaged continuation");
        const uint64_t a = Decode(m.data.data(), l.sizeof_addr);
        if (a > l.size - l.base) throw FileError(where + " continues outside the file");
        chunks.emplace_back(l.base + a, Decode(m.data.data() + l.sizeof_addr, l.sizeof_size));
      } else if (m.type == kAttributeMessage || m.type == kAttributeInfoMessage || m.type == kDatatypeMessage) {
        out.push_back(std::move(m));
      }
    }
  }
  return out;
}

size_t Pad8(size_t n) { return (n + 7) / 8 * 8; }

/// A variable-length string's datatype (format specification IV.A.2.d: class and version, 3
/// bytes of class bits, 4 bytes of size, then for class 9 the base type) must have a base of one
/// byte per character: libhdf5 allocates the declared length times the base's size, so a crafted
/// base size of 1e8 made a 16-character string allocate 1.6 GB (hdf5_fuzzer).
void CheckStringDatatype(const unsigned char* t, size_t n, const std::string& what) {
  if (n < 8 + 8 || (t[0] & 0x0f) != 9 || (t[1] & 0x0f) != 1)
    throw FileError(what + " is not stored as a variable-length string");
  const uint64_t base = Decode(t + 8 + 4, 4);
  if (base != 1) throw FileError(what + ": its characters are declared " + std::to_string(base) + " bytes wide, expected 1");
}

}  // namespace

void CheckStoredStrings(hid_t file, hid_t dataset, size_t n, size_t max_bytes, const std::string& what) {
  if (n == 0) return;
  const hid_t dcpl = H5Dget_create_plist(dataset);
  if (dcpl < 0) throw FileError("HDF5: reading the creation properties of " + what + " failed");
  const H5D_layout_t layout = H5Pget_layout(dcpl);
  H5Pclose(dcpl);
  if (layout != H5D_CONTIGUOUS)
    throw FileError(what + " is not stored contiguously (atc writes its strings contiguously; a compact or chunked "
                           "string dataset is not read)");
  const haddr_t offset = H5Dget_offset(dataset);
  if (offset == HADDR_UNDEF) return;  // never written: every string is empty (no reference to follow)
  const FileLayout l = LayoutOf(file, what);
  {
    H5O_info_t info;
    if (H5Oget_info2(dataset, &info, H5O_INFO_BASIC) < 0)
      throw FileError("HDF5: reading the object header of " + what + " failed (a damaged file?)");
    bool typed = false;
    for (const HeaderMessage& m : ReadHeaderMessages(l, info.addr, what)) {
      if (m.type != kDatatypeMessage) continue;
      if (typed || (m.flags & 0x02) != 0) throw FileError(what + " has a shared or repeated datatype, which atc does not read");
      CheckStringDatatype(m.data.data(), m.data.size(), what);
      typed = true;
    }
    if (!typed) throw FileError(what + " has no datatype in its object header");
  }
  const size_t ref_bytes = 4 + l.sizeof_addr + 4;
  if (n > (l.size / ref_bytes) || offset > l.size || l.size - offset < n * ref_bytes)
    throw FileError(what + " declares " + std::to_string(n) + " strings, more than the file stores");
  std::vector<unsigned char> refs(n * ref_bytes);
  if (!ReadAt(l.fd, offset, refs.data(), refs.size())) throw FileError(what + " cannot be read");
  CheckReferences(l, refs.data(), n, max_bytes, what);
}

void CheckAttributeMessages(hid_t object, const std::string& what) {
  const hid_t file = H5Iget_file_id(object);
  if (file < 0) throw FileError("HDF5: finding the file of " + what + " failed");
  struct Closer {
    hid_t id;
    ~Closer() { H5Fclose(id); }
  } closer{file};
  const FileLayout l = LayoutOf(file, what);
  H5O_info_t info;
  if (H5Oget_info2(object, &info, H5O_INFO_BASIC) < 0)
    throw FileError("HDF5: reading the object header of " + what + " failed (a damaged file?)");
  for (const HeaderMessage& m : ReadHeaderMessages(l, info.addr, what)) {
    if (m.type != kAttributeMessage) continue;
    if ((m.flags & 0x02) != 0) throw FileError(what + " has an attribute stored as a shared message, which atc does not read");
    const std::vector<unsigned char>& d = m.data;
    const std::string bad = what + " has a damaged attribute message";
    if (d.size() < 8 || d[0] < 1 || d[0] > 3) throw FileError(bad + " (unknown version)");
    const unsigned version = d[0];
    const size_t name_size = static_cast<size_t>(Decode(&d[2], 2));
    const size_t type_size = static_cast<size_t>(Decode(&d[4], 2));
    const size_t space_size = static_cast<size_t>(Decode(&d[6], 2));
    const size_t name_at = version == 3 ? 9 : 8;
    auto span = [&](size_t n) { return version == 1 ? Pad8(n) : n; };
    const size_t end = name_at + span(name_size) + span(type_size) + span(space_size);
    if (name_size == 0 || end > d.size()) throw FileError(bad + " (its parts exceed its " + std::to_string(d.size()) + " bytes)");
    if (d[name_at + name_size - 1] != 0) throw FileError(bad + " (its name has no terminating NUL)");
  }
}

void CheckStoredAttributeStrings(hid_t object, const char* name, size_t n, size_t max_bytes, const std::string& what) {
  if (n == 0) return;
  const hid_t file = H5Iget_file_id(object);
  if (file < 0) throw FileError("HDF5: finding the file of " + what + " failed");
  struct Closer {
    hid_t id;
    ~Closer() { H5Fclose(id); }
  } closer{file};
  const FileLayout l = LayoutOf(file, what);
  H5O_info_t info;
  if (H5Oget_info2(object, &info, H5O_INFO_BASIC) < 0) throw FileError("HDF5: reading the object header that holds " + what + " failed (a damaged file?)");
  const std::vector<HeaderMessage> messages = ReadHeaderMessages(l, info.addr, what);
  const size_t ref_bytes = 4 + l.sizeof_addr + 4;
  const size_t name_len = std::strlen(name);
  bool dense = false;
  for (const HeaderMessage& m : messages) {
    if (m.type == kAttributeInfoMessage) {
      // Dense storage is in use when its fractal heap address (after version, flags and an
      // optional 2-byte maximum creation index) is defined.
      if (m.data.size() >= 2) {
        const size_t at = 2 + ((m.data[1] & 0x01) ? 2 : 0);
        if (m.data.size() >= at + l.sizeof_addr) {
          const uint64_t heap = Decode(m.data.data() + at, l.sizeof_addr);
          const uint64_t undefined = l.sizeof_addr >= 8 ? UINT64_MAX : (uint64_t{1} << (8 * l.sizeof_addr)) - 1;
          dense = dense || heap != undefined;
        }
      }
      continue;
    }
    const std::vector<unsigned char>& d = m.data;
    if (d.size() < 8) continue;
    const unsigned version = d[0];
    if (version < 1 || version > 3) continue;
    const size_t name_size = static_cast<size_t>(Decode(&d[2], 2));
    const size_t type_size = static_cast<size_t>(Decode(&d[4], 2));
    const size_t space_size = static_cast<size_t>(Decode(&d[6], 2));
    const size_t name_at = version == 3 ? 9 : 8;
    if (name_size != name_len + 1 || d.size() < name_at + name_size ||
        std::memcmp(&d[name_at], name, name_len) != 0)
      continue;
    if ((m.flags & 0x02) != 0)
      throw FileError(what + " is stored as a shared message, which atc does not read");
    const size_t type_at = version == 1 ? name_at + Pad8(name_size) : name_at + name_size;
    if (d.size() < type_at || d.size() - type_at < type_size) throw FileError(what + " has a damaged datatype");
    if (version >= 2 && (d[1] & 0x01) != 0) throw FileError(what + " has a shared datatype, which atc does not read");
    CheckStringDatatype(&d[type_at], type_size, what);
    const size_t data_at = version == 1 ? name_at + Pad8(name_size) + Pad8(type_size) + Pad8(space_size)
                                        : name_at + name_size + type_size + space_size;
    if (data_at > d.size() || (d.size() - data_at) / ref_bytes < n)
      throw FileError(what + " stores fewer bytes than its " + std::to_string(n) + " strings need");
    CheckReferences(l, d.data() + data_at, n, max_bytes, what);
    return;
  }
  if (dense) throw FileError(what + " is in dense attribute storage, which atc does not read (atc writes compact attributes)");
  throw FileError(what + " was not found in its object header");
}

}  // namespace atc::io
