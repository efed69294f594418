// Tests for atomic artefact writing (core/src/atomic_file.cc): a reader sees the old file or the
// complete new one, never a partial one, even when the writer is killed mid-write.

#include <gtest/gtest.h>

#include "unit/test_support.h"
#include <signal.h>
#include <stdlib.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/error.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/stage.h"

namespace phenopod {
namespace {
namespace fs = std::filesystem;

using test::MakeTempDir;

using test::WriteText;

std::vector<fs::path> TemporariesIn(const fs::path& dir) {
  std::vector<fs::path> out;
  for (const auto& entry : fs::recursive_directory_iterator(dir))
    if (IsTemporaryArtefactName(entry.path())) out.push_back(entry.path());
  return out;
}

class AtomicFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = MakeTempDir();
    SetupLogging("atomic_file_test", spdlog::level::off);
  }
  void TearDown() override {
    SetupLogging("atomic_file_test", spdlog::level::off);  // drops stage log files
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  fs::path dir_;
};

TEST_F(AtomicFileTest, WriteFileAtomicCreatesAndReplacesCompletely) {
  const fs::path f = dir_ / "nested" / "folder" / "cloud.ply";
  WriteFileAtomic(f, std::string(10000, 'a'));
  EXPECT_EQ(ReadFile(f), std::string(10000, 'a'));
  WriteFileAtomic(f, "short");
  EXPECT_EQ(ReadFile(f), "short");  // no tail of the longer old content
  WriteFileAtomic(f, "");
  EXPECT_EQ(ReadFile(f), "");
  const std::string binary("\0\1\2\xff\n\r", 6);
  WriteFileAtomic(f, binary);
  EXPECT_EQ(ReadFile(f), binary);
  EXPECT_TRUE(TemporariesIn(dir_).empty());
}

TEST_F(AtomicFileTest, CommitWritesDestinationAndRemovesTemporary) {
  const fs::path f = dir_ / "labels.ply";
  fs::path temporary;
  {
    AtomicOutputFile out(f);
    temporary = out.temporary_path();
    EXPECT_EQ(temporary.parent_path(), dir_);  // same folder, so the rename is atomic
    EXPECT_TRUE(IsTemporaryArtefactName(temporary));
    out.Write("hello ");
    std::fputs("world", out.file());
    EXPECT_TRUE(fs::exists(temporary));
    EXPECT_FALSE(fs::exists(f));  // nothing at the destination until Commit
    out.Commit();
    EXPECT_FALSE(fs::exists(temporary));
  }
  EXPECT_EQ(ReadFile(f), "hello world");
  EXPECT_FALSE(fs::exists(temporary));
}

TEST_F(AtomicFileTest, DestroyedWithoutCommitLeavesOldContent) {
  const fs::path f = dir_ / "labels.ply";
  WriteText(f, "old content");
  fs::path temporary;
  {
    AtomicOutputFile out(f);
    temporary = out.temporary_path();
    out.Write(std::string(100000, 'n'));
    EXPECT_EQ(ReadFile(f), "old content");
  }
  EXPECT_EQ(ReadFile(f), "old content");
  EXPECT_FALSE(fs::exists(temporary));
  EXPECT_TRUE(TemporariesIn(dir_).empty());
}

TEST_F(AtomicFileTest, DestroyedWithoutCommitLeavesNoDestination) {
  const fs::path f = dir_ / "labels.ply";
  fs::path temporary;
  {
    AtomicOutputFile out(f);
    temporary = out.temporary_path();
    out.Write("partial");
  }
  EXPECT_FALSE(fs::exists(f));
  EXPECT_FALSE(fs::exists(temporary));
}

TEST_F(AtomicFileTest, ExceptionDuringWritingLeavesOldContent) {
  const fs::path f = dir_ / "phytomers.json";
  WriteText(f, "old");
  try {
    AtomicOutputFile out(f);
    out.Write("new and half");
    throw std::runtime_error("the writer failed");
  } catch (const std::runtime_error&) {
  }
  EXPECT_EQ(ReadFile(f), "old");
  EXPECT_TRUE(TemporariesIn(dir_).empty());
}

TEST_F(AtomicFileTest, TwoWritersGetDistinctTemporaries) {
  const fs::path f = dir_ / "a.txt";
  AtomicOutputFile one(f);
  AtomicOutputFile two(f);
  EXPECT_NE(one.temporary_path(), two.temporary_path());
  one.Write("one");
  two.Write("two");
  two.Commit();
  one.Commit();  // the last rename wins, and each is whole
  EXPECT_EQ(ReadFile(f), "one");
  EXPECT_TRUE(TemporariesIn(dir_).empty());
}

TEST_F(AtomicFileTest, FailedRenameLeavesDestinationAndNoTemporary) {
  const fs::path f = dir_ / "occupied";
  fs::create_directories(f / "inside");  // a non-empty folder: rename over it fails
  EXPECT_THROW(WriteFileAtomic(f, "data"), InternalError);
  EXPECT_TRUE(fs::is_directory(f / "inside"));
  EXPECT_TRUE(TemporariesIn(dir_).empty());
}

TEST_F(AtomicFileTest, UncreatableTemporaryIsAnInternalError) {
  WriteText(dir_ / "file", "x");
  EXPECT_THROW(WriteFileAtomic(dir_ / "file" / "below.txt", "data"), InternalError);
}

TEST_F(AtomicFileTest, TemporaryNamesAreRecognised) {
  EXPECT_TRUE(IsTemporaryArtefactName("cloud.ply.tmp.1234.0"));
  EXPECT_TRUE(IsTemporaryArtefactName("/work/p03/segment/labels.ply.tmp.123.0"));
  EXPECT_TRUE(IsTemporaryArtefactName("segment.json.tmp.99.17"));
  EXPECT_FALSE(IsTemporaryArtefactName("cloud.ply"));
  EXPECT_FALSE(IsTemporaryArtefactName("segment.json"));
  EXPECT_FALSE(IsTemporaryArtefactName("/tmp/work/cloud.ply"));  // ".tmp." only counts in the name
  EXPECT_FALSE(IsTemporaryArtefactName("tmp.ply"));
  AtomicOutputFile out(dir_ / "x.ply");
  EXPECT_TRUE(IsTemporaryArtefactName(out.temporary_path()));
  EXPECT_FALSE(IsTemporaryArtefactName(dir_ / "x.ply"));
}

TEST_F(AtomicFileTest, ReadFileErrors) {
  try {
    ReadFile(dir_ / "nope");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), dir_ / "nope");
    EXPECT_NE(std::string(e.what()).find("does not exist"), std::string::npos) << e.what();
  }
  try {
    ReadFile(dir_);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("is a folder"), std::string::npos) << e.what();
  }
}

// A partial temporary file left in a stage folder by a killed writer is never the artefact, and
// a stage that starts work deletes it.
TEST_F(AtomicFileTest, LeftoverTemporaryIsNotTheArtefactAndPrepareRemovesIt) {
  const fs::path input = dir_ / "reconstruct" / "cloud.ply";
  WriteText(input, "cloud");
  const fs::path out = dir_ / "segment";
  WriteText(out / "labels.ply.tmp.123.0", "ply\nformat binary_little_endian 1.0\nelement vert");
  WriteText(out / "stereo" / "depth_maps" / "a.png.geometric.bin.tmp.123.1", "partial");
  WriteText(out / "segment.json.tmp.123.2", "{\"format\": \"phenopod.segm");
  StageSpec spec{"segment", out, {input}, {"labels.ply"}, Json{{"k", 1}}, {"segment"}, false};
  {
    StageRun run(spec);
    EXPECT_TRUE(run.Prepare());  // the leftover is not labels.ply, nor a marker
    EXPECT_FALSE(fs::exists(out / "labels.ply.tmp.123.0"));
    EXPECT_FALSE(fs::exists(out / "segment.json.tmp.123.2"));
    EXPECT_FALSE(fs::exists(out / "stereo" / "depth_maps" / "a.png.geometric.bin.tmp.123.1"));
    EXPECT_TRUE(fs::is_directory(out / "stereo" / "depth_maps"));
    EXPECT_THROW(run.Complete(Json::object()), InternalError);  // labels.ply was never written
    EXPECT_FALSE(fs::exists(StageMarkerPath(out, "segment")));
  }
  // After a complete run, a leftover beside a deleted artefact still does not stand in for it.
  {
    StageRun run(spec);
    ASSERT_TRUE(run.Prepare());
    WriteFileAtomic(run.Output("labels.ply"), "labels");
    run.Complete(Json::object());
  }
  fs::remove(out / "labels.ply");
  WriteText(out / "labels.ply.tmp.456.0", "half");
  {
    StageRun run(spec);
    EXPECT_TRUE(run.Prepare());
    EXPECT_FALSE(fs::exists(out / "labels.ply.tmp.456.0"));
  }
}

// Forks a writer that streams a large file through AtomicOutputFile and is killed with SIGKILL
// mid-write: the destination never holds a partial file.
void KillWriterMidWrite(const fs::path& destination) {
  int pipe_fds[2];
  ASSERT_EQ(::pipe(pipe_fds), 0);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    ::close(pipe_fds[0]);
    try {
      AtomicOutputFile out(destination);
      const std::string chunk(1 << 20, 'p');
      for (int i = 0; i < 32; ++i) {
        out.Write(chunk);
        if (i == 3) {
          std::fflush(out.file());  // some of the body is on disk now
          const char started = 's';
          if (::write(pipe_fds[1], &started, 1) != 1) ::_exit(3);
        }
      }
      std::fflush(out.file());
      // Never reaches Commit: wait here, mid-write, for the SIGKILL.
      for (;;) ::pause();
    } catch (...) {
      ::_exit(2);
    }
  }
  ::close(pipe_fds[1]);
  char started = 0;
  const ssize_t got = ::read(pipe_fds[0], &started, 1);
  ::close(pipe_fds[0]);
  int status = 0;
  if (got != 1) {
    ::waitpid(child, &status, 0);
    FAIL() << "the writer did not start (status " << status << ")";
  }
  ASSERT_EQ(::kill(child, SIGKILL), 0);
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status));
  EXPECT_EQ(WTERMSIG(status), SIGKILL);
}

TEST_F(AtomicFileTest, SigkillMidWriteLeavesNoDestination) {
  const fs::path f = dir_ / "reconstruct" / "cloud.ply";
  KillWriterMidWrite(f);
  EXPECT_FALSE(fs::exists(f));
  // The killed writer's temporary remains, under a name no reader takes for the artefact.
  const auto leftovers = TemporariesIn(dir_);
  ASSERT_EQ(leftovers.size(), 1u);
  EXPECT_EQ(leftovers[0].parent_path(), f.parent_path());
  EXPECT_EQ(leftovers[0].filename().string().rfind("cloud.ply.tmp.", 0), 0u);
  EXPECT_GE(fs::file_size(leftovers[0]), 4u << 20);
}

TEST_F(AtomicFileTest, SigkillMidWriteLeavesOldContent) {
  const fs::path f = dir_ / "reconstruct" / "cloud.ply";
  WriteText(f, "the old, complete cloud");
  KillWriterMidWrite(f);
  EXPECT_EQ(ReadFile(f), "the old, complete cloud");
}

}  // namespace
}  // namespace phenopod
